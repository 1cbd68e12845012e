"""Start-up: the default extraction path imports no heavy SciPy module; its FIR is SciPy's."""

import subprocess
import sys

import numpy as np
import pytest
from scipy import signal

from toolwatch.preprocess import _firwin_lowpass


@pytest.mark.parametrize("q", [2, 3, 7, 8, 13, 20, 40])
def test_decimation_fir_is_scipy_firwin_bit_for_bit(q):
    ours = _firwin_lowpass(20 * q + 1, 1.0 / q)
    np.testing.assert_array_equal(ours, signal.firwin(20 * q + 1, 1.0 / q, window="hamming"))


def test_default_extraction_path_imports_no_scipy_signal_optimize_stats_or_fft():
    code = ("import sys, numpy as np\n"
            "from toolwatch.preprocess import Preprocessor\n"
            "from toolwatch.narx import identify\n"
            "from toolwatch.nofrf import NofrfPlan, Excitation\n"
            "rng = np.random.default_rng(0)\n"
            "u = rng.standard_normal(51200); y = np.convolve(u, [0.5, 0.3], 'same') + 0.1 * u**2\n"
            "pre = Preprocessor(target_fs=2560.0).apply(u, y, 51200.0)\n"
            "m = identify(pre.u, pre.y, fs=pre.fs)\n"
            "NofrfPlan(Excitation.sinc(167.0, 177.0, pre.fs, duration=2.0, resolution=0.25), 3)"
            ".evaluate(m, warn=False)\n"
            "print(sorted(k for k in sys.modules if k in ('scipy.signal', 'scipy.optimize',"
            " 'scipy.stats', 'scipy.fft', 'pandas')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
