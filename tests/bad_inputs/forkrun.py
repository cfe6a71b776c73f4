"""Run many ``mastaim`` command lines, each in its own process, paying the imports once.

``python -m tests.bad_inputs.forkrun CASES.json RESULTS.json``: CASES is a list of
``{"id", "argv", "cwd", "fsize_limit"?}``.  The parent imports the CLI and every
module a verb imports, then for each case forks: the child sets its working
folder (and, for a "full disk", RLIMIT_FSIZE with SIGXFSZ ignored, so a write
past the limit fails with EFBIG as on a full disk), sends its stdout/stderr to
files and runs the console entry point exactly as ``mastaim ARGV`` does.  An
exception that escapes the entry point is printed as Python prints it (a
traceback) and exits 1, as an uncaught exception would.  The parent records
the exit status and both streams.  Each case thus runs in a fresh process that
shares nothing with the others.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import sys
import tempfile
import time
import traceback

TIMEOUT_S = 240


def _preload() -> None:
    import pipeline.app.adhoc  # noqa: F401
    import pipeline.app.cli  # noqa: F401
    import pipeline.app.day  # noqa: F401
    import pipeline.app.replay  # noqa: F401
    import pipeline.products.sheet  # noqa: F401
    import pipeline.tools.simulator.closed_loop  # noqa: F401
    import pipeline.tools.simulator.truth  # noqa: F401


def _child(case: dict, out_path: str, err_path: str) -> None:
    code = 1
    try:
        os.chdir(case["cwd"])
        if case.get("fsize_limit"):
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            lim = int(case["fsize_limit"])
            resource.setrlimit(resource.RLIMIT_FSIZE, (lim, lim))
        fo = os.open(out_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        fe = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fo, 1)
        os.dup2(fe, 2)
        sys.stdout = open(1, "w", closefd=False)
        sys.stderr = open(2, "w", closefd=False)
        for k, v in (case.get("env") or {}).items():
            os.environ[k] = v
        from pipeline.app import render
        from pipeline.app.cli import main

        # the consoles were made at import; point them at this child's streams
        render.out.file = sys.stdout
        render.err.file = sys.stderr
        sys.argv = ["mastaim", *case["argv"]]
        try:
            main()
            code = 0
        except SystemExit as exc:
            c = exc.code
            code = c if isinstance(c, int) else (0 if c is None else 1)
        except BaseException:  # noqa: BLE001 - what an uncaught exception does: traceback, exit 1
            traceback.print_exc()
            code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def run_cases(cases: list[dict]) -> list[dict]:
    _preload()
    results = []
    tmp = tempfile.mkdtemp(prefix="forkrun-")
    for case in cases:
        out_path, err_path = os.path.join(tmp, "out"), os.path.join(tmp, "err")
        t0 = time.perf_counter()
        pid = os.fork()
        if pid == 0:
            _child(case, out_path, err_path)
        deadline = time.monotonic() + TIMEOUT_S
        status = None
        while status is None:
            done, st = os.waitpid(pid, os.WNOHANG)
            if done:
                status = st
            elif time.monotonic() > deadline:
                os.kill(pid, signal.SIGKILL)
                _, status = os.waitpid(pid, 0)
                status = -999
            else:
                time.sleep(0.01)
        code = os.waitstatus_to_exitcode(status) if status != -999 else None
        with open(out_path, errors="replace") as fh:
            stdout = fh.read()
        with open(err_path, errors="replace") as fh:
            stderr = fh.read()
        results.append({"id": case["id"], "code": code, "stdout": stdout, "stderr": stderr,
                        "seconds": round(time.perf_counter() - t0, 3)})
    return results


def main() -> None:
    cases_file, results_file = sys.argv[1], sys.argv[2]
    with open(cases_file) as fh:
        cases = json.load(fh)
    with open(results_file, "w") as fh:
        json.dump(run_cases(cases), fh)


if __name__ == "__main__":
    main()
