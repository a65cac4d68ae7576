"""``python -m uav_rompc.mcap_bag recover BAG``: :func:`~uav_rompc.mcap_bag.recovery.recover_bag`."""

from __future__ import annotations

import sys

from uav_rompc.mcap_bag.format import BagError
from uav_rompc.mcap_bag.recovery import recover_bag


def main(argv: list[str] | None = None) -> int:
    """``python -m uav_rompc.mcap_bag recover BAG [-o OUT] [--overwrite]`` (:func:`recover_bag`)."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m uav_rompc.mcap_bag",
        description="Tools for the recorder's rosbag2 MCAP bags.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser(
        "recover", help="write the complete records of an unfinished bag to a new bag"
    )
    rec.add_argument("bag", help="bag directory (or its .mcap file) of an unfinished recording")
    rec.add_argument("-o", "--out", help="new bag directory (default: BAG_recovered)")
    rec.add_argument("--overwrite", action="store_true", help="replace an earlier bag in OUT")
    args = parser.parse_args(argv)
    try:
        out, counts = recover_bag(args.bag, args.out, overwrite=args.overwrite)
    except BagError as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 2
    total = sum(counts.values())
    print(
        f"recovered {total} messages to {out}: " + ", ".join(f"{t} {n}" for t, n in counts.items())
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
