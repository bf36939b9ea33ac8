#!/usr/bin/env python3
"""The cart configuration an accuracy run is fused with: the simulated run's own run.toml (what
the cart believes) with the survey the simulator wrote, PnP ranges and the survey's tape sigma,
as `truthcart demo` configures its cart (fusion/cli/src/commands/demo.rs, write_cart_config).

usage: cart_config.py RUN_DIR OUT.toml
"""
import json
import sys
import tomllib


def literal(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(literal(x) for x in v) + "]"
    raise TypeError(type(v))


def emit(prefix, table, lines):
    if prefix:
        lines.append(f"[{prefix}]")
    for k, v in table.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {literal(v)}")
    for k, v in table.items():
        if isinstance(v, dict):
            emit(f"{prefix}.{k}" if prefix else k, v, lines)


def main():
    run, out = sys.argv[1], sys.argv[2]
    with open(f"{run}/run.toml", "rb") as f:
        cfg = tomllib.load(f)
    markers = cfg.setdefault("markers", {})
    markers["landmarks"] = f"{run}/truth/survey.csv"
    markers["range_method"] = "pnp"
    noise = cfg.setdefault("noise", {})
    # The simulator's survey is a tape measurement with 12 mm per axis (sim::truth).
    noise["landmark_prior_sigma_m"] = 0.012
    noise["bearing_sigma_deg"] = 0.2
    noise["pnp_range_sigma_m"] = 0.01
    lines = []
    emit("", cfg, lines)
    with open(out, "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
