"""``shadowmatch obs convert INPUT... -o epochs.jsonl``: any observation files → JSON Lines epochs.

``-`` as an INPUT reads standard input, ``-o -`` writes the epochs to standard output (the summary then
goes to stderr); ``--json`` prints the summary as JSON."""

from __future__ import annotations

import argparse
from typing import Any

from shadowmatch.cli.stdio import add_json_flag

__all__ = ["register"]


def register(subparsers: Any) -> None:
    """Add ``obs`` (with ``convert``) to the CLI; the formats are the registry's
    (:data:`shadowmatch.core.obs.readers.READERS`)."""
    from shadowmatch.core.obs.readers import READERS, readable_formats

    p = subparsers.add_parser("obs", help="GNSS observations: convert NMEA, Android, RINEX to JSON Lines epochs")
    sub = p.add_subparsers(dest="obs_command", metavar="ACTION")
    needs_nav = ", ".join(r.name for r in READERS.values() if r.needs_nav)
    c = sub.add_parser(
        "convert",
        help="read observation files (format detected from content) and write JSON Lines epochs",
        description=f"Read observation files ({readable_formats()}) and write one Epoch per line. Files of "
        f"{needs_nav} need --nav (or RINEX navigation files among the inputs).",
    )
    c.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="observation files (and optionally RINEX nav files); '-': standard input")
    c.add_argument("-o", "--output", required=True, help="output JSON Lines file ('-': standard output)")
    c.add_argument("--format", choices=tuple(READERS), default=None,
                   help="force the input format (default: detect from content)")
    c.add_argument("--nav", nargs="+", default=[], metavar="NAVFILE", help="RINEX navigation files")
    c.add_argument("--date", default=None, help="UTC date YYYY-MM-DD for NMEA logs without RMC/ZDA")
    c.add_argument("--el-mask-deg", type=float, default=15.0, help="SPP elevation mask [deg] (RINEX)")
    add_json_flag(c, "the summary (epochs written, reader counts)")
    c.set_defaults(handler=_convert)
    p.set_defaults(handler=lambda args: (p.print_help(), 2)[1])


def _convert(args: argparse.Namespace) -> int:
    from datetime import date

    from shadowmatch.core.errors import ObservationError
    from shadowmatch.core.obs.observations import ReadStats
    from shadowmatch.core.obs.obsio import read_observations, write_jsonl

    d = None
    if args.date:
        try:
            d = date.fromisoformat(args.date)
        except ValueError as exc:
            raise ObservationError(f"--date {args.date!r}: not a YYYY-MM-DD date") from exc
    st = ReadStats()
    kwargs: dict[str, Any] = {}
    if args.el_mask_deg != 15.0:
        from shadowmatch.core.gnss.spp import SppOptions

        kwargs["opts"] = SppOptions(el_mask_deg=args.el_mask_deg)
    from dataclasses import asdict

    from shadowmatch.cli.stdio import claim_stdout, emit, input_path, output_path

    to_stdout = claim_stdout(args, args.output)
    inputs = [input_path(p) for p in args.inputs]
    epochs = read_observations(inputs, args.format, nav=args.nav, date=d, stats=st, **kwargs)
    with output_path(args.output, suffix=".jsonl") as out:
        n = write_jsonl(epochs, out)
    emit(args, {"epochs": n, "output": args.output, "stats": asdict(st)},
         f"wrote {n} epochs to {args.output} ({st.summary()})", stdout_is_data=to_stdout)
    return 0
