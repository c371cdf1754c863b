"""``maglev firmware bundle``: its arguments and its command (the bundle itself is maglev.pil.bundle)."""
from __future__ import annotations

from pathlib import Path

from ..options import dt_s
from ..pil import bundle


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="firmware_command", metavar="ACTION")
    sub.required = True
    p = sub.add_parser("bundle", help="build the .mpy files, main.py and frozen config a board needs",
                       description=bundle.__doc__.split("\n\n")[0])
    p.add_argument("--target", choices=tuple(bundle.MARCH), required=True,
                   help="unix (plain .mpy, the stand-in), rp2 (armv6m), stm32 (armv7emsp), esp32 (xtensawin)")
    p.add_argument("--rig", metavar="FILE", help="rig TOML or bundled rig name (tools/rigs/)")
    p.add_argument("--gains", metavar="FILE", help="TOML with [proposed] / [nftsmc1] / [nftsmc2] tables")
    p.add_argument("--dt", type=dt_s, default=1e-3, help="control period, s (default 0.001)")
    p.add_argument("--out", required=True, help="output folder")


def main(args) -> int:
    from ..config.gains import load_gains
    from ..config.rigfile import load_rig
    from ..outputs.files import prepare_out_dir

    rig = load_rig(args.rig)
    gains = load_gains(args.gains)
    prepare_out_dir(args.out, kinds=(), who="maglev firmware bundle")
    out = Path(args.out)
    info = bundle.build_bundle(args.target, out, rig, gains, args.dt)
    print(f"maglev firmware bundle: {args.target} ({info['march'] or 'no -march'}), {len(info['files'])} files "
          f"in {out}, config check {info['check']}; flashing: {out / 'README.md'}")
    return 0
