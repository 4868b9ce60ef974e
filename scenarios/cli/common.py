"""What the ``rig`` command modules share: the exit codes, the help formatter and argument helpers."""
from __future__ import annotations

import argparse
from pathlib import Path

EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT, EXIT_BUG = 0, 1, 2, 3


class ParagraphFormatter(argparse.HelpFormatter):
    """Wraps each paragraph of a description to the terminal, keeping blank lines between them."""

    def _fill_text(self, text, width, indent):
        import textwrap

        return "\n\n".join(textwrap.fill(" ".join(par.split()), width, initial_indent=indent,
                                           subsequent_indent=indent) for par in text.split("\n\n"))


def is_log(arg: str) -> bool:
    """Whether ``arg`` names a log: a .csv or .parquet file, or a run folder holding one."""
    p = Path(arg)
    return (p.is_file() and p.suffix in (".csv", ".parquet")) or (
        p.is_dir() and ((p / "log.csv").exists() or (p / "log.parquet").exists()))


def tolerances(items) -> dict:
    """``--tolerance KEY=NUMBER`` items (repeatable) as a dict; a malformed one is bad input."""
    from ..errors import ScenarioError

    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ScenarioError(f"--tolerance {item!r}: expected KEY=NUMBER, e.g. cup_rms_mm=2")
    return out


def load_scenario(name):
    """A scenario by library name or file (imported late: ``rig --help`` needs none of it)."""
    from ..schema import load_scenario as load

    return load(name)


def read_run_log(target):
    """``(log, None)``, or ``(None, why)`` when ``target`` is a run that stopped before its first row (an
    incomplete log with nothing in it: the command fails, accepted or not; ``why`` says so and why)."""
    from ..errors import EmptyRunLogError
    from ..logs.format import read_log

    try:
        return read_log(target), None
    except EmptyRunLogError as e:
        return None, f"{e.path} is an incomplete log with no rows: {e.reason}"


def incomplete_note(command: str, log, accept: bool) -> str | None:
    """Print a note when ``log`` is not a whole run; the reason when that must fail the command
    (not ``accept``), else None."""
    from ..logs.format import incomplete_reason

    why = incomplete_reason(log)
    if why is None:
        return None
    print(f"{command}: {log.path} is an incomplete log: {why}" +
          (" (accepted: --accept-incomplete)" if accept else "; --accept-incomplete to accept it"))
    return None if accept else f"{log.path} is an incomplete log"


def log_files(path) -> list:
    """The files of the log at ``path`` (its CSV, Parquet and metadata, and the events beside it)."""
    from ..logs.format import meta_path_for

    path = Path(path)
    return [path, path.with_suffix(".csv"), path.with_suffix(".parquet"), meta_path_for(path.with_suffix(".csv")),
            path.parent / "events.csv"]


def refuse_overwrite(outputs, inputs, flag: str = "--out") -> None:
    """LogError (exit 2) when writing ``outputs`` would replace one of ``inputs``: the log a command reads is
    never overwritten by what it writes."""
    from ..errors import LogError

    ins = {Path(p).resolve() for p in inputs}
    for out in outputs:
        if Path(out).resolve() in ins:
            raise LogError(f"{flag} {out}: that would overwrite {out}, which this command reads; give another "
                           "file or folder")


def output_file(path, flag: str) -> None:
    """Check ``path`` (None: the option was not given) can be a file to write (``flag`` names the option):
    LogError (exit 2) for an empty name or an existing folder, before any work is done."""
    from ..errors import LogError

    if path is None:
        return
    if str(path).strip() in ("", "."):
        raise LogError(f"{flag}: expected a file name, got an empty one")
    if Path(path).is_dir():
        raise LogError(f"{flag} {path}: that is a folder; give a file name (in it, e.g. {Path(path) / 'out'})")

