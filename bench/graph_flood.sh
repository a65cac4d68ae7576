#!/usr/bin/env bash
# A realtime flight under a flood of forged and malformed messages (docs/security.md,
# "Denial of service"):
#
#   bench/graph_flood.sh OUT_DIR [BUNDLE]
#
# hostile_traffic at 2000 Hz asked per topic (well-formed far and near stamps, NaN,
# wrong sizes, duplicates) on every topic the graph reads, from 2 s before the start;
# scenario A, 20 s, realtime, disturbances on, the five-process graph, authenticated.
# Prints the hostile tool's reach and the plant's, estimator's and controller's last
# statuses (deadline misses, latency, lost measurements, skipped substeps). The readers'
# queue depth is msgs_util.qos.SUPERVISED_DEPTH.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${1:?usage: bench/graph_flood.sh OUT_DIR [BUNDLE]}"
BUNDLE="${2:-$ROOT/out/controller_bundle.npz}"
# shellcheck source=../scripts/setup_env.sh
source "$ROOT/scripts/setup_env.sh"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-88}"
mkdir -p "$OUT"
python -m msgs_util.hostile --bundle "$BUNDLE" --rate 2000 --duration 60 --seed 1 \
    --faults random,non_finite,wrong_size,near_future,duplicate >"$OUT/hostile.log" 2>&1 &
HOSTILE=$!
trap 'kill -INT $HOSTILE 2>/dev/null || true' EXIT
sleep 2
code=0
bash "$ROOT/scripts/run_graph.sh" --bundle "$BUNDLE" --mode realtime --duration 20 \
    --disturbances on --out "$OUT" >"$OUT/run.log" 2>&1 || code=$?
kill -INT $HOSTILE
wait $HOSTILE || true
echo "run_graph exit $code; $(tail -n 1 "$OUT/hostile.log")"
python - "$OUT/graph_A_realtime" <<'PY'
import sys

from offline.reports.graph_report import last_statuses

st = last_statuses(sys.argv[1])
keys = {
    "/plant": ("deadline_misses", "latency_ms_median", "latency_ms_p99", "rejected_messages"),
    "/estimator": ("lost_measurements", "rejected_messages", "rejected_unauthenticated"),
    "/controller": ("skipped_steps", "late_plans", "rejected_messages"),
}
for node, names in keys.items():
    print(node, {k: st[node].get(k) for k in names})
PY
