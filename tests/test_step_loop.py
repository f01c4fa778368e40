"""The compiled step loop equals its own source run as plain Python (NUMBA_DISABLE_JIT=1).

The compiled 625-term sums are reassociated into vector lanes (``expert.SUMS``), the plain
ones run in feature order: steps and contacts must agree exactly, angles, values and weights
to the last few bits.
"""
import os
import subprocess
import sys

import numpy as np

import expert
from step_loop_probe import probe

HERE = os.path.dirname(os.path.abspath(__file__))


def test_jitted_and_plain_python_step_loop_agree_on_contacts_trajectories_and_weights(tmp_path):
    assert hasattr(expert.run_steps, "py_func")          # it really is compiled here
    jitted, plain = tmp_path / "jit.npz", tmp_path / "plain.npz"
    probe(jitted)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1",
               PYTHONPATH=os.pathsep.join([os.path.dirname(HERE), HERE]))
    subprocess.run([sys.executable, os.path.join(HERE, "step_loop_probe.py"), str(plain)],
                   check=True, env=env, cwd=HERE, timeout=600)
    a, b = np.load(jitted), np.load(plain)
    assert sorted(a.files) == sorted(b.files)
    for name in a.files:
        if name.startswith("end_"):                      # steps, object touched: exact
            np.testing.assert_array_equal(a[name][:2], b[name][:2], err_msg=name)
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12, atol=1e-14, err_msg=name)
    # The probe really learnt something and moved the arm.
    assert np.abs(a["actor_w_0"]).max() > 0 and np.abs(a["critic_w_1"]).max() > 0
    assert np.ptp(a["q_0_0"], axis=0).max() > 0.05
