"""Build the example oscillator FMUs next to this file (or into --out).

    python scenarios/examples/build_oscillator_fmu.py            # oscillator.fmu   (pythonfmu, FMI 2.0 CS)
    python scenarios/examples/build_oscillator_fmu.py --fmi 3    # oscillator3.fmu  (pythonfmu3, FMI 3.0 ME + CS)
    python scenarios/examples/build_oscillator_fmu.py --model vanderpol   # vanderpol.fmu (pythonfmu, FMI 2.0 CS)

The FMUs run Python inside the process that loads them, so they work with dcukf (and fmpy) in this Python
environment; they need the generator package installed (``pythonfmu``; ``pythonfmu3`` for --fmi 3).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCES = {
    2: ("pythonfmu", "oscillator_slave.py", "Oscillator", "oscillator.fmu"),
    3: ("pythonfmu3", "oscillator3_slave.py", "Oscillator3", "oscillator3.fmu"),
}
#: the other example plants (FMI 2.0, pythonfmu): --model name -> (generator, script, model class, FMU file)
MODELS = {"vanderpol": ("pythonfmu", "vanderpol_slave.py", "VanDerPol", "vanderpol.fmu")}


def build(fmi: int = 2, out: Path = HERE, model: str = "oscillator") -> Path:
    """Build the FMI ``fmi`` (2 or 3) oscillator FMU (``model`` "vanderpol": the Van der Pol FMU, FMI 2.0)
    into folder ``out``; returns the .fmu path."""
    tool, script, model, name = SOURCES[fmi] if model == "oscillator" else MODELS[model]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="dcukf-example-") as tmp:
        r = subprocess.run(
            [sys.executable, "-m", tool, "build", "-f", str(HERE / script), "-d", tmp], capture_output=True, text=True
        )
        built = Path(tmp) / f"{model}.fmu"  # both generators name the file after the model class
        if r.returncode != 0 or not built.is_file():
            raise RuntimeError(f"{tool} build of {script} failed (is {tool} installed?):\n{r.stderr or r.stdout}")
        dest = out / name
        shutil.move(str(built), dest)
    return dest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default 2)")
    ap.add_argument("--out", type=Path, default=HERE, help="output folder (default: next to this script)")
    ap.add_argument("--model", choices=("oscillator", *MODELS), default="oscillator", help="which example plant")
    args = ap.parse_args(argv)
    print(build(args.fmi, args.out, args.model))
    return 0


if __name__ == "__main__":
    sys.exit(main())
