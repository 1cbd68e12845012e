"""Progress visible from the start: bars at once on a terminal, log lines without one.

Issue 14: "a stage's bar appears only when its first item finishes (the quick demo's
simulate stage showed nothing for 77 s), bars vanish at the end, and without a terminal
nothing is printed at all."
"""

from __future__ import annotations

import io
import time

from rich.console import Console

from toolwatch.cli import main
from toolwatch.cli._progress import StageProgress


def _logged(**kw):
    out = io.StringIO()
    now = [0.0]
    progress = StageProgress(Console(file=out, width=200), terminal=False,
                             clock=lambda: now[0], timer=False, **kw)
    return progress, out, now


def test_without_a_terminal_a_line_every_few_seconds_even_before_the_first_item():
    progress, out, now = _logged(interval=5.0)
    with progress:
        progress("simulate", 0, 108)
        assert out.getvalue() == ""  # bad input fails within the first second, alone
        now[0] = 1.0
        progress.tick()  # nothing finished yet, and still a line: it is running
        now[0] = 3.0
        progress.tick()
        now[0] = 6.5
        progress("simulate", 27, 108)
        now[0] = 9.0
        progress("simulate", 30, 108)  # under 5 s since the last line: quiet
        now[0] = 12.0
        progress.tick()
        now[0] = 20.0
        progress("simulate", 108, 108)
        progress("features (nofrf, stats)", 0, 3240)
        now[0] = 21.0
        progress.tick()
    assert out.getvalue().splitlines() == [
        "simulate: 0/108 (0 %), 1 s elapsed",
        "simulate: 27/108 (25 %), 6 s elapsed, ETA 20 s",
        "simulate: 30/108 (28 %), 12 s elapsed, ETA 31 s",
        "simulate: 108/108 done in 20 s",
        "features (nofrf, stats): 0/3240 (0 %), 1 s elapsed",
    ]


def test_the_timer_logs_a_stage_whose_items_take_long():
    out = io.StringIO()
    with StageProgress(Console(file=out, width=200), terminal=False, interval=0.2) as p:
        p("simulate", 0, 4)
        time.sleep(0.9)
    lines = out.getvalue().splitlines()
    assert len(lines) >= 2 and all(line.startswith("simulate: 0/4 (0 %), ") for line in lines)


def test_on_a_terminal_each_bar_shows_at_once_and_stays():
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=120, color_system=None)
    with StageProgress(console) as p:
        assert not p._bar.live.transient  # the bars stay on screen at the end
        p("simulate", 0, 6)
        p.advance("simulate", 6)
        p("features (stats)", 0, 90)
    text = out.getvalue()
    assert "simulate" in text and "6/6" in text
    assert "features (stats)" in text and "0/90" in text  # shown before any item finished
    assert "ETA" in text


def test_disabled_counts_silently():
    out = io.StringIO()
    with StageProgress(Console(file=out), enabled=False) as p:
        p("x", 0, 2)
        p.advance("x", 2)
    assert out.getvalue() == "" and p.stages["x"].finished


def test_simulate_command_logs_its_stage_without_a_terminal(tmp_path, capsys):
    code = main(["simulate", str(tmp_path / "sim"), "--tools", "1", "--layers", "1",
                 "--rounds", "1", "--snapshots", "1", "--quick"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "simulating round cuts: 1/1 done in" in err


def test_demo_announces_the_simulate_stage_before_the_first_round_cut(tmp_path, monkeypatch):
    import toolwatch.simulate
    from toolwatch._errors import ToolwatchError
    from toolwatch.study import run_demo

    calls: list[tuple[str, int, int]] = []
    seen_at_start: list[tuple[str, int, int]] = []

    def fake_simulate(*args, **kwargs):
        seen_at_start.extend(calls)
        raise ToolwatchError("stop before simulating")

    monkeypatch.setattr(toolwatch.simulate, "simulate_experiment", fake_simulate)
    try:
        run_demo(tmp_path / "out", quick=True, cache_dir=tmp_path / "cache", n_workers=1,
                 progress=lambda *a: calls.append(a))
    except ToolwatchError:
        pass
    assert seen_at_start == [("simulate", 0, 2 * 6 * 6)]
