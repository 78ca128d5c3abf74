"""``altraj report``: figures and a one-page summary (index.md, index.html) of a study."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", metavar="STUDY.h5", help="study store written by a study run")
    parser.add_argument(
        "--reference",
        metavar="REF.h5",
        help="reference trajectory to measure the errors against "
        "(default: the store's own reference and stored errors)",
    )
    parser.add_argument(
        "--robustness",
        metavar="FILE.json",
        help="output of 'altraj bench robustness': adds the Fig. 13 plot",
    )
    parser.add_argument(
        "--out", metavar="DIR", help="report directory (default: <STUDY>_report/ next to it)"
    )


def run(args: argparse.Namespace) -> int:
    from altraj.orchestrator.report import build_report

    for path in build_report(args.study, args.reference, args.robustness, args.out):
        print(path)
    return 0
