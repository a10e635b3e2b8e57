"""Run every figure script of this folder into OUT (default out/shapes) and print their numbers."""

import importlib
import json
import sys
from pathlib import Path

SCRIPTS = ("triangle_tilings", "triangle_tori", "triangle_tracking", "box3d_run")


def main(out_dir="out/shapes", show=False):
    out = {}
    for name in SCRIPTS:
        out[name] = importlib.import_module(f"shape_figures.{name}").main(Path(out_dir), show=show)
    return out


if __name__ == "__main__":
    print(json.dumps(main(*(sys.argv[1:2] or ["out/shapes"]), show=True), indent=1, default=str))
