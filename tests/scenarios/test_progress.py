"""The progress bar as CI logs see it (not a terminal): a line per tenth, counts as counts."""
import io

from scenarios.progress import QUIET_S, Progress


def test_a_line_per_tenth_and_robot_seconds_with_their_rate():
    out = io.StringIO()
    bar = Progress(1000, "run", scale=0.01, stream=out)
    for k in range(0, 1001, 50):
        bar.update(k)
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 11 and lines[0].startswith("run   0%") and lines[-1].startswith("run 100%")
    assert "10.0/10.0 s" in lines[-1] and "x real time" in lines[-1]


def test_a_budget_not_spent_finishes_at_what_was_done():
    out = io.StringIO()
    bar = Progress(150, "calibrate", unit="replays", stream=out)
    for k in (2, 18, 70, 108):
        bar.update(k)
    bar.finish(108)
    bar.close()
    last = out.getvalue().splitlines()[-1]
    assert last.startswith("calibrate 100% 108/108 replays (wall "), last
    assert "real time" not in last


def test_disabled_writes_nothing():
    out = io.StringIO()
    bar = Progress(10, "quiet", stream=out, enabled=False)
    bar.update(10)
    bar.finish(10)
    bar.close()
    assert out.getvalue() == ""


def test_the_count_never_passes_the_total():
    out = io.StringIO()
    bar = Progress(40, "calibrate", unit="replays", stream=out)
    bar.update(48)  # a caller that overspends still shows 40/40, never 48/40
    bar.close()
    assert "40/40 replays" in out.getvalue() and "48" not in out.getvalue() and "120%" not in out.getvalue()


def test_a_heartbeat_line_when_the_work_has_been_quiet():
    out = io.StringIO()
    bar = Progress(100, "calibrate", unit="replays", stream=out)
    bar.update(3)
    lines = len(out.getvalue().splitlines())
    bar.beat(now=bar._last_line + 0.5 * QUIET_S)  # not yet quiet for long: nothing
    assert len(out.getvalue().splitlines()) == lines
    bar.beat(now=bar._last_line + QUIET_S)
    assert out.getvalue().splitlines()[-1].startswith("calibrate   3% 3/100 replays") and "working" in out.getvalue()
    with bar.heartbeat(period=0.01):  # the thread starts and stops cleanly
        bar.update(50)
    bar.close()


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_on_a_terminal_it_is_a_tqdm_bar_redrawn_in_place():
    out = _Terminal()
    bar = Progress(1000, "run", scale=0.01, stream=out)
    assert bar._tqdm is not None
    for k in range(0, 1001, 100):
        bar.update(k)
    bar.beat()  # the heartbeat redraws the same line
    bar.close()
    text = out.getvalue()
    assert "\r" in text and text.count("\n") <= 1  # one line, redrawn in place
    last = text.rstrip("\n").split("\r")[-1]
    assert last.startswith("run 100%|") and "10.0/10.0 s" in last, last


def test_on_a_terminal_a_budget_not_spent_also_finishes_at_what_was_done():
    out = _Terminal()
    bar = Progress(150, "calibrate", unit="replays", stream=out)
    bar.update(108)
    bar.finish(108)
    bar.close()
    last = out.getvalue().rstrip("\n").split("\r")[-1]
    assert last.startswith("calibrate 100%|") and "108/108 replays" in last, last


def test_on_a_real_pseudo_terminal_that_reports_no_size_the_bar_still_shows():
    import os
    import pty

    master, slave = pty.openpty()  # a pty's window is 0 x 0 until someone sets it; tqdm would hide its bar
    with os.fdopen(slave, "w", encoding="utf-8") as stream:
        bar = Progress(10, "calibrate", unit="replays", stream=stream)
        bar.update(10)
        bar.close()
        text = os.read(master, 65536).decode()
    os.close(master)
    assert "calibrate 100%|" in text and "10/10 replays" in text, repr(text)
