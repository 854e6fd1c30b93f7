"""``shadowmatch fit-cn0``: the receiver model, fitted on labelled data (``LABELS.csv``) or self-calibrated
on unlabelled observations against an archive (``--archive A OBS…``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from shadowmatch.cli.stdio import add_json_flag


def register(sub: Any) -> None:
    p = sub.add_parser(
        "fit-cn0",
        help="fit P(LOS | C/N0) on LOS/NLOS-labelled data, or self-calibrate a receiver on unlabelled observations",
        description="Two ways. LABELS.csv: fit P(LOS | C/N0) = a0 + a1·c + a2·c² by least squares on C/N0 values and "
        "LOS/NLOS labels (the smartLoc CSV works as it is); use the JSON with `shadowmatch match --cn0-model`. "
        "--archive ARCHIVE OBS…: self-calibrate on unlabelled observations (no truth: EM over the 3D model's "
        "visibility predictions about the conventional fixes): P(LOS | C/N0, elevation, constellation), "
        "P(LOS | not tracked), the pseudorange σ and the NLOS delay; use the JSON with `shadowmatch match "
        "--calibration`, or pass its fields as the `config` of the server's /v1/match and the client's match.",
    )
    p.add_argument("inputs", nargs="+", metavar="FILE",
                   help="LABELS.csv, or with --archive: observation files (any mix, as for `match`); '-': standard input")
    p.add_argument("-o", "--output", required=True, help="where to write the model (JSON; '-': standard output)")
    p.add_argument("--archive", type=Path, help="skymask archive: self-calibrate on unlabelled observations")
    p.add_argument("--nav", nargs="*", type=Path, default=[], help="RINEX navigation files (with --archive)")
    p.add_argument("--motion", choices=("static", "walk", "drive"), default="walk", help="with --archive")
    p.add_argument("--height-offset-m", type=float, default=0.0, help="with --archive: model datum → ellipsoidal")
    p.add_argument("--degree", type=int, default=2, help="labels: polynomial degree (default 2)")
    p.add_argument("--cn0-column", help="labels: name of the C/N0 column (default: detected)")
    p.add_argument("--label-column", help="labels: name of the label column (default: detected; names with "
                   "'nlos' mean 1 = NLOS)")
    p.add_argument("--dataset", help="labels: dataset name recorded in the provenance (default: the file name)")
    add_json_flag(p, "the summary, with the fitted model,")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if args.archive is not None:
        return _self_calibrate(args)
    from shadowmatch.core.errors import InputError
    from shadowmatch.evaluation.cn0fit import fit_labels_file

    if len(args.inputs) != 1:
        raise InputError("fitting on labels takes one LABELS.csv (for observation files add --archive ARCHIVE)")
    from shadowmatch.cli.stdio import claim_stdout, emit, input_path, output

    to_stdout = claim_stdout(args, args.output)
    model = fit_labels_file(
        input_path(args.inputs[0], suffix=".csv"), degree=args.degree,
        dataset=args.dataset or (None if args.inputs[0] != "-" else "stdin"), cn0_column=args.cn0_column,
        label_column=args.label_column,
    )
    doc = model.model_dump(mode="json")
    with output(args.output) as f:
        f.write(json.dumps(doc, indent=2) + "\n")
    pv = model.provenance
    coef = ", ".join(f"{a:.6g}" for a in model.coefficients)
    emit(args, {"output": args.output, "model": doc},
         f"fitted on {pv['n_samples']} samples ({pv['n_los']} LOS, {pv['n_nlos']} NLOS): coefficients [{coef}]; "
         f"P(LOS) = 0.5 at {pv['cn0_at_p50_dbhz']} dB-Hz -> {args.output}", stdout_is_data=to_stdout)
    return 0


def _self_calibrate(args: argparse.Namespace) -> int:
    from shadowmatch.cli.stdio import claim_stdout, emit, input_path, output
    from shadowmatch.core.match.calibration import calibrate
    from shadowmatch.core.match.matching import MatchConfig
    from shadowmatch.core.obs.obsio import read_observations
    from shadowmatch.core.tiles.archive import ArchiveReader

    to_stdout = claim_stdout(args, args.output)
    epochs = read_observations([input_path(p) for p in args.inputs], nav=args.nav)
    with ArchiveReader(args.archive) as tiles:
        cal = calibrate(epochs, tiles, MatchConfig(motion=args.motion, height_offset_m=args.height_offset_m))
    cal.provenance["inputs"] = [Path(p).name for p in args.inputs]
    cal.provenance["archive"] = args.archive.name
    from shadowmatch.core.gnss.signalnoise import signal_noise

    # the receiver's pseudorange noise per signal, from SPP's residuals (the matcher's σ is per constellation)
    cal.provenance["pr_sigma_per_signal_m"] = {k: {"n": v.n, "sigma0_m": round(v.sigma0_m, 3), "p68_m": round(v.p68_m, 3),
                                                   "cn0_median_dbhz": round(v.cn0_median_dbhz, 1)}
                                               for k, v in signal_noise(epochs).items()}
    with output(args.output) as f:
        f.write(cal.model_dump_json(indent=2) + "\n")
    emit(args, {"output": args.output, "calibration": cal.model_dump(mode="json")},
         f"self-calibrated on {cal.provenance['n_epochs']} epochs: P(LOS) = 0.5 at "
         f"{cal.cn0_model.threshold_dbhz():.1f} dB-Hz (45° elevation), P(LOS | not tracked) {cal.p_untracked:.2f}, "
         f"pseudorange σ0 {cal.pr_sigma0_m:.2f} m, NLOS delay {cal.nlos_delay_m:.0f} m -> {args.output}",
         stdout_is_data=to_stdout)
    return 0
