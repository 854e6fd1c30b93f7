"""``shadowmatch fit-cn0 LABELS.csv -o coeffs.json``: fit P(LOS | C/N0) on labelled data (Ng et al. 2021)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser(
        "fit-cn0",
        help="fit the probabilistic scheme's P(LOS | C/N0) polynomial on LOS/NLOS-labelled data",
        description="Fit P(LOS | C/N0) = a0 + a1·c + a2·c² by least squares on a CSV of C/N0 values and LOS/NLOS "
        "labels (the smartLoc CSV works as it is). Use the JSON with `shadowmatch match --cn0-model`.",
    )
    p.add_argument("labels", type=Path, help="CSV with a C/N0 column and a LOS or NLOS label column")
    p.add_argument("-o", "--output", type=Path, required=True, help="where to write the coefficients (JSON)")
    p.add_argument("--degree", type=int, default=2, help="polynomial degree (default 2)")
    p.add_argument("--cn0-column", help="name of the C/N0 column (default: detected)")
    p.add_argument("--label-column", help="name of the label column (default: detected; names with 'nlos' mean 1 = NLOS)")
    p.add_argument("--dataset", help="dataset name recorded in the provenance (default: the file name)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from shadowmatch.evaluation.cn0fit import fit_labels_file

    model = fit_labels_file(
        args.labels, degree=args.degree, dataset=args.dataset, cn0_column=args.cn0_column, label_column=args.label_column
    )
    args.output.write_text(json.dumps(model.model_dump(mode="json"), indent=2) + "\n", encoding="utf-8")
    pv = model.provenance
    coef = ", ".join(f"{a:.6g}" for a in model.coefficients)
    print(f"fitted on {pv['n_samples']} samples ({pv['n_los']} LOS, {pv['n_nlos']} NLOS): coefficients [{coef}]; "
          f"P(LOS) = 0.5 at {pv['cn0_at_p50_dbhz']} dB-Hz -> {args.output}")
    return 0
