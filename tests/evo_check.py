#!/usr/bin/env python3
"""Reference numbers from evo for `gaze::analysis::trajectory`.

Given a reference and an estimate TUM file, runs evo's Python API the way `evo_ape` and
`evo_rpe` do (nearest-time association, optional Umeyama alignment, translation-part
APE/RPE) and prints the statistics as JSON on stdout, so that an integration test can
compare them with ours to 1e-6. Needs evo (`pip install evo`; checked with evo 1.38.1).

    tests/evo_check.py ref.tum est.tum [--align se3|sim3|none] [--delta 1] [--delta-unit f|m]
                       [--all-pairs] [--t-max-diff 0.01] [--t-offset 0.0]
"""

import argparse
import copy
import json

from evo.core import metrics, sync
from evo.tools import file_interface


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ref")
    parser.add_argument("est")
    parser.add_argument("--align", choices=["none", "se3", "sim3"], default="none")
    parser.add_argument("--delta", type=float, default=1.0)
    parser.add_argument("--delta-unit", choices=["f", "m"], default="f")
    parser.add_argument("--delta-tol", type=float, default=0.1)
    parser.add_argument("--all-pairs", action="store_true")
    parser.add_argument("--t-max-diff", type=float, default=0.01)
    parser.add_argument("--t-offset", type=float, default=0.0)
    args = parser.parse_args()

    traj_ref = file_interface.read_tum_trajectory_file(args.ref)
    traj_est = file_interface.read_tum_trajectory_file(args.est)
    # As evo/cli/ape.py and rpe.py: traj_ref.sync_with(traj_est, ...).
    traj_ref, traj_est = sync.associate_trajectories(
        traj_ref, traj_est, max_diff=args.t_max_diff, offset_2=args.t_offset
    )
    # As evo/main_ape.py: traj_est.align(traj_ref, correct_scale, only_scale=False).
    traj_est = copy.deepcopy(traj_est)
    scale = 1.0
    if args.align != "none":
        _, _, scale = traj_est.align(traj_ref, correct_scale=args.align == "sim3")

    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((traj_ref, traj_est))
    unit = metrics.Unit.frames if args.delta_unit == "f" else metrics.Unit.meters
    rpe = metrics.RPE(
        metrics.PoseRelation.translation_part,
        delta=args.delta,
        delta_unit=unit,
        rel_delta_tol=args.delta_tol,
        all_pairs=args.all_pairs,
    )
    rpe.process_data((traj_ref, traj_est))

    def stats(metric) -> dict:
        values = metric.get_all_statistics()
        return {key: float(value) for key, value in values.items()} | {
            "count": int(len(metric.error))
        }

    print(
        json.dumps(
            {
                "associated": int(traj_ref.num_poses),
                "first_stamp_ref_s": float(traj_ref.timestamps[0]),
                "first_stamp_est_s": float(traj_est.timestamps[0]),
                "scale": float(scale),
                "ref_path_length_m": float(traj_ref.path_length),
                "ape": stats(ape),
                "rpe": stats(rpe),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
