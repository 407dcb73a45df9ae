"""Command line: ``python -m bci_data.standin --out DIR ...`` writes a stand-in dataset folder."""
from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Sequence

from .participant import TUNINGS
from .plan import SERIES_MAKEUP
from .writer import DEFAULT_SEED, generate_dataset


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: write a stand-in dataset folder."""
    ap = argparse.ArgumentParser(
        prog="python -m bci_data.standin",
        description="Write a synthetic WAY-EEG-GAL folder (WS, HS and AllLifts MAT-files).")
    ap.add_argument("--out", required=True, help="dataset folder to write (P{p}/ inside)")
    ap.add_argument("--participants", type=int, nargs="+", default=[1], help="participant numbers")
    ap.add_argument("--series", type=int, nargs="+", default=[1], help="series numbers, 1..9")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help="random seed")
    ap.add_argument("--no-hs", action="store_true", help="do not write the HS (continuous) files")
    ap.add_argument("--grip-sign", type=int, choices=(-1, 1), default=-1,
                    help="sign of compression in the stored FZ and GF columns (-1: as the real files)")
    ap.add_argument("--movement-dose", type=float, default=1.0,
                    help="scale of the EEG's movement component, >= 0 (0: none at all)")
    ap.add_argument("--movement-lead-s", type=float, default=None,
                    help="lead of the movement component over the hand for every participant, s "
                         "(default: each participant's own)")
    ap.add_argument("--tuning", choices=TUNINGS, default="linear",
                    help="the movement sources as functions of the kinematics")
    ap.add_argument("--mixing-drift", type=float, default=0.0,
                    help="relative drift of the movement sources' scalp mixing between series")
    ap.add_argument("--write-sources", action="store_true",
                    help="also write P{p}/SOURCES_P{p}_S{s}.npy, the noiseless movement sources")
    args = ap.parse_args(argv)
    knobs = {"movement_dose": args.movement_dose, "movement_lead_s": args.movement_lead_s,
             "tuning": args.tuning, "mixing_drift": args.mixing_drift}
    try:
        t0 = time.perf_counter()
        root = generate_dataset(args.out, args.participants, args.series, seed=args.seed,
                                with_hs=not args.no_hs, grip_sign=args.grip_sign,
                                write_sources=args.write_sources, **knobs)
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    dt = time.perf_counter() - t0
    n_lifts = sum(SERIES_MAKEUP[s][3] for s in set(args.series)) * len(set(args.participants))
    print(json.dumps({"root": str(root), "participants": sorted(set(args.participants)),
                      "series": sorted(set(args.series)), "seed": args.seed, "lifts": n_lifts,
                      **knobs, "write_sources": args.write_sources, "seconds": round(dt, 2)}))
    return 0


