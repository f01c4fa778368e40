import os
import sys

from hypothesis import settings

# Tests import the flat top-level modules from the checkout (also without `pip install -e`).
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# Property tests draw the same examples on every run, so that a failure reproduces
# (HYPOTHESIS_PROFILE=explore draws new ones).
settings.register_profile("project", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "project"))
