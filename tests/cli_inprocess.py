"""``mavlift`` run in the test's own process through ``mavlift.cli.main(argv)``, answered as
``subprocess.run(..., capture_output=True, text=True)`` would answer: for the checks of commands that only read
files and print (``configs``, ``gains``, bad arguments). A fresh ``python -m mavlift`` costs a second of CPU in
imports alone; the suite starts enough of them elsewhere (every flight, every documented command) to know the
real process works.

Same as the process: the working folder (``cwd``), the exit code (argparse's ``SystemExit`` included) and
what reaches stdout and stderr. A traceback is not turned into text: it fails the test where it is raised.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
from pathlib import Path

from mavlift.cli import main


def mavlift_in_process(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    out, err = io.StringIO(), io.StringIO()
    here = Path.cwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:  # argparse: --help, a usage error
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(["mavlift", *args], int(code), out.getvalue(), err.getvalue())
