"""Run the validation scripts (``docs/validation/*.py``) when the docs are built: their tables and figures land
in ``docs/_generated/``, which the validation pages include. Nothing there is typed by hand, and nothing is
kept from an earlier build.

The scripts that measure times (the benchmarks, the studies' scaling) run first and alone. The others run as
processes side by side, as many as the machine has cores, while sphinx-gallery runs the gallery; the build
waits for them before it reads the pages."""

import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
OUT = HERE / "_generated"
TIMED = ("benchmarks", "studies")      # their numbers are times: nothing may run beside them
_running: dict = {}


def _cli_reference() -> None:
    """The command line's reference, from the Typer app itself (``typer microvib.cli utils docs``), its
    headings one level down to sit under the page's own."""
    done = subprocess.run([sys.executable, "-m", "typer", "microvib.cli", "utils", "docs", "--name", "microvib"],
                          capture_output=True, text=True, check=True)
    lines = []
    for line in done.stdout.replace("\x08", "").splitlines():
        lines.append("#" + line if line.startswith("#") else line)
    (OUT / "cli.md").write_text("\n".join(lines) + "\n")


def _script(script: Path) -> tuple[int, str, float]:
    """One validation script in its own process: its exit code, its output and its wall time [s]."""
    started = time.perf_counter()
    done = subprocess.run([sys.executable, str(script), str(OUT)], capture_output=True, text=True)
    return done.returncode, done.stdout + done.stderr, time.perf_counter() - started


def _report(script: Path, result: tuple[int, str, float]) -> None:
    code, output, wall = result
    if code:
        raise RuntimeError(f"docs/validation/{script.name} exited with {code}:\n{output[-6000:]}")
    print(f"[generated] {script.name}: {wall:.0f} s", flush=True)


def _start(app) -> None:
    if OUT.exists():
        shutil.rmtree(OUT)
    OUT.mkdir()
    _cli_reference()
    skip = {name.strip() for name in os.environ.get("MICROVIB_DOCS_SKIP", "").split(",") if name.strip()}
    scripts = []
    for script in sorted((HERE / "validation").glob("*.py")):
        if script.stem in skip:            # a local build that leaves a slow script out: said on the page
            (OUT / f"{script.stem}.md").write_text(f"*({script.name} was left out of this build: "
                                                   "MICROVIB_DOCS_SKIP.)*\n")
        else:
            scripts.append(script)
    for script in [s for s in scripts if s.stem in TIMED]:
        _report(script, _script(script))
    pool = ThreadPoolExecutor(max_workers=os.cpu_count() or 1)
    _running.update({script: pool.submit(_script, script) for script in scripts if script.stem not in TIMED})
    pool.shutdown(wait=False)


def _wait(app, env, docnames) -> None:
    for script in sorted(_running):
        _report(script, _running.pop(script).result())


def setup(app):
    app.connect("builder-inited", _start, priority=100)     # before the gallery's, which then runs beside them
    app.connect("env-before-read-docs", _wait)
    return {"version": "1", "parallel_read_safe": True}
