"""Run the validation scripts (``docs/validation/*.py``) when the docs are built: their tables and figures land
in ``docs/_generated/``, which the validation pages include. Nothing there is typed by hand, and nothing is
kept from an earlier build."""

import os
import runpy
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
OUT = HERE / "_generated"


def _cli_reference() -> None:
    """The command line's reference, from the Typer app itself (``typer microvib.cli utils docs``), its
    headings one level down to sit under the page's own."""
    done = subprocess.run([sys.executable, "-m", "typer", "microvib.cli", "utils", "docs", "--name", "microvib"],
                          capture_output=True, text=True, check=True)
    lines = []
    for line in done.stdout.replace("\x08", "").splitlines():
        lines.append("#" + line if line.startswith("#") else line)
    (OUT / "cli.md").write_text("\n".join(lines) + "\n")


def _run(app):
    if OUT.exists():
        shutil.rmtree(OUT)
    OUT.mkdir()
    _cli_reference()
    quick = {name.strip() for name in os.environ.get("MICROVIB_DOCS_SKIP", "").split(",") if name.strip()}
    for script in sorted((HERE / "validation").glob("*.py")):
        if script.stem in quick:           # a local build that leaves a slow script out: said on the page
            (OUT / f"{script.stem}.md").write_text(f"*({script.name} was left out of this build: "
                                                   "MICROVIB_DOCS_SKIP.)*\n")
            continue
        started = time.perf_counter()
        sys.argv = [str(script), str(OUT)]
        runpy.run_path(str(script), run_name="__main__")
        print(f"[generated] {script.name}: {time.perf_counter() - started:.0f} s", flush=True)


def setup(app):
    app.connect("builder-inited", _run)
    return {"version": "1", "parallel_read_safe": True}
