#!/usr/bin/env python3
"""The accuracy table of scripts/accuracy-selfcal: for each case (held-out offsets, none), the
final geo-tags against the truth and each self-calibrated quantity against what the simulator
applied (the run's sim.toml readout plus truth/offsets.toml).

usage: table.py WORK_DIR LOOPS
"""
import json
import math
import sys
import tomllib


def main():
    work, loops = sys.argv[1], sys.argv[2]
    rows = []
    for case in ["heldout", "none"]:
        run = f"{work}/{case}-{loops}"
        with open(f"{work}/{case}.json") as f:
            summary = json.load(f)
        with open(f"{run}/sim.toml", "rb") as f:
            sim = tomllib.load(f)["sim"]
        offsets = {}
        try:
            with open(f"{run}/truth/offsets.toml", "rb") as f:
                offsets = tomllib.load(f)
        except FileNotFoundError:
            pass
        head = offsets.get("head", {})
        lidar = offsets.get("lidar", {})
        s1 = offsets.get("sensors", {}).get("s1", {})
        true_delay = sim["camera"]["clock"]["readout_s"] + offsets.get("camera", {}).get("delay_s", 0.0)
        cal = summary["self_calibration"]
        t = cal["time_offset"]
        h = cal["head"]
        tilt = cal["tilt"]
        height = cal["height"]
        final = summary["truth"]["final"]
        online = summary["truth"]["online"]
        deg = math.degrees
        # What the facing sensor (s1) sees of the head relative to the LIDAR: the head's yaw,
        # s1's own, less the LIDAR's.
        true_yaw = head.get("dyaw_deg", 0.0) + s1.get("dyaw_deg", 0.0) - lidar.get("dyaw_deg", 0.0)
        rows.append((case, [
            ("final geo-tags: position RMSE / max", f"{final['position_rmse_m']*100:.2f} / {final['position_max_m']*100:.2f} cm"),
            ("final geo-tags: orientation RMSE / max", f"{final['heading_rmse_deg']:.3f} / {final['heading_max_deg']:.3f} deg"),
            ("online geo-tags: position RMSE / max", f"{online['position_rmse_m']*100:.2f} / {online['position_max_m']*100:.2f} cm"),
            ("online geo-tags: orientation RMSE / max", f"{online['heading_rmse_deg']:.3f} / {online['heading_max_deg']:.3f} deg"),
            ("landmark RMSE", f"{summary['truth']['landmark_rmse_m']*100:.2f} cm"),
            ("camera delay: measured (sigma) / true", "not constrained" if "delay_s" not in t else f"{t['delay_s']*1e3:.2f} ({t['sigma_s']*1e3:.2f}) / {true_delay*1e3:.2f} ms"),
            # The run does not tell the head's translation in the plane (fusion::selfcal).
            ("head dx: measured / true", f"not measured / {head.get('dx_m', 0.0)*1e3:+.1f} mm"),
            ("head dy: measured / true", f"not measured / {head.get('dy_m', 0.0)*1e3:+.1f} mm"),
            ("head dyaw seen by s1, relative to the LIDAR: measured (sigma) / true", f"{deg(h['correction']['dyaw_rad']):+.3f} ({deg(h['sigma']['dyaw_rad']):.3f}) / {true_yaw:+.3f} deg" if "correction" in h else "not constrained"),
            ("head droll: measured (sigma) / true", f"{deg(tilt['droll_rad']):+.3f} ({deg(tilt['sigma_roll_rad']):.3f}) / {head.get('droll_deg', 0.0):+.3f} deg" if "droll_rad" in tilt else "not constrained"),
            ("head dpitch: measured (sigma) / true", f"{deg(tilt['dpitch_rad']):+.3f} ({deg(tilt['sigma_pitch_rad']):.3f}) / {head.get('dpitch_deg', 0.0):+.3f} deg" if "dpitch_rad" in tilt else "not constrained"),
            ("head dz: measured (sigma) / true", f"{height['dz_m']*1e3:+.1f} ({height['sigma_m']*1e3:.1f}) / {head.get('dz_m', 0.0)*1e3:+.1f} mm" if height else "not constrained"),
        ]))
    names = [r[0] for r in rows[0][1]]
    print(f"| {loops}-loop run | " + " | ".join("held-out offsets" if c == "heldout" else "no offsets" for c, _ in rows) + " |")
    print("|---|" + "---|" * len(rows))
    for i, name in enumerate(names):
        print(f"| {name} | " + " | ".join(r[1][i][1] for r in rows) + " |")


if __name__ == "__main__":
    main()
