"""run_study from a script with process workers: a clear error, not BrokenProcessPool.

Issue 14: "From Python, run_study without an `if __name__ == "__main__"` guard dies with
BrokenProcessPool (spawned workers); docs/study.md does not say so."
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SCRIPT = """
from toolwatch.features import SignalStatsExtractor
from toolwatch.parallel import get_executor
from toolwatch.study import run_study

CHARTS = {{"stats": {{"features": "stats", "label": "signal features", "table": "paper",
                      "chart": "t2", "pca": False, "window": 5, "limit": "kde",
                      "alpha": 0.01, "run_length": 3, "arl": False}}}}


def study():
    with get_executor("processes", n_workers=1) as ex:
        result = run_study({manifest!r}, None, feature_sets=("stats",),
                           extractors={{"stats": SignalStatsExtractor()}}, charts=CHARTS,
                           executor=ex)
    print("finished", sorted(result.tools))

{call}
"""


def _run(tmp_path: Path, manifest: Path, call: str) -> subprocess.CompletedProcess[str]:
    script = tmp_path / "my_study.py"
    script.write_text(textwrap.dedent(SCRIPT).format(manifest=str(manifest), call=call))
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)


@pytest.mark.slow
def test_unguarded_script_gets_the_fix_not_broken_process_pool(experiment, tmp_path):
    done = _run(tmp_path, experiment, "study()")
    assert done.returncode == 1
    assert "finished" not in done.stdout
    # the worker: one line instead of multiprocessing's bootstrapping traceback
    assert ("toolwatch: run_study was called while a worker process imported the main "
            "script; put the call under `if __name__ == \"__main__\":`") in done.stderr
    assert "An attempt has been made to start a new process" not in done.stderr
    # the parent: a ToolwatchError with the fix, the pool's own traceback left out
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("toolwatch._errors.ToolwatchError: the worker processes of "
                           "run_study stopped (BrokenProcessPool); if run_study runs from a "
                           "script, put the call under")
    assert "The above exception was the direct cause" not in done.stderr


@pytest.mark.slow
def test_guarded_script_runs_with_process_workers(experiment, tmp_path):
    done = _run(tmp_path, experiment, 'if __name__ == "__main__":\n    study()')
    assert done.returncode == 0, done.stderr
    assert "finished ['T1', 'T2']" in done.stdout
