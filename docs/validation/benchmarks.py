"""The benchmarks as measured when the docs are built (python docs/validation/benchmarks.py OUT): writes
OUT/benchmarks.md, the text of ``microvib bench`` and the machine it ran on."""

import os
import platform
import sys
from pathlib import Path

from microvib.bench import format_benchmarks, run_benchmarks

if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    result = run_benchmarks(progress=lambda m: None, long_minutes=(1.0,))
    text = format_benchmarks(result)
    where = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    (out / "benchmarks.md").write_text(f"Measured on {where}:\n\n```text\n{text}\n```\n")
    print(text)
