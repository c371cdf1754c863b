"""``maglev plot DIR [--format FMT[,FMT]]``: redraw the figures of a finished run from its files
(maglev.outputs.replot, which says which runs' folders it reads)."""
from __future__ import annotations

from pathlib import Path

from ..outputs.files import FIGURE_FORMATS, format_option
from ..outputs.replot import redraw


def add_arguments(p):
    p.add_argument("dir", metavar="DIR", help="the output folder of a finished run")
    p.add_argument("--format", type=format_option(), default=FIGURE_FORMATS[:1], metavar="FMT[,FMT]",
                   help="png, svg, pdf (figures) and mat (the run's MAT file), comma-separated (default png)")


def main(args):
    files = redraw(args.dir, args.format)
    print(f"wrote {len(files)} files in {args.dir}: {', '.join(Path(f).name for f in files)}")
    return 0
