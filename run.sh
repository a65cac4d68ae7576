#!/usr/bin/env bash
# Main job: set up the environment (first call installs it), run the offline pipeline
# (CFD model, ROM, error bounds, controller bundle, reference scenarios), then fly
# scenario A on the ROS 2 node graph with every topic recorded to MCAP: in lockstep
# (the `graph` section: plots and equivalence read back from the recording), then 60 s
# in realtime at 100 Hz with disturbances and noise, composed (the `graph_realtime` section:
# deadline misses and measurement-to-command latency). Writes into out/ unless --out DIR
# is given; other arguments go to `python -m offline.cli run`. With --model FILE --spec
# SPEC, a generic LTI plant: the synthesis, its bundle and report, then the spec's
# scenario (disturbances and noise drawn, as in the `scenario` section) on the node graph,
# its plant's topics Float64MultiArrays: lockstep (`graph`, compared with the reference
# simulator) and realtime, composed (`graph_realtime`), both read back from MCAP.
# Then the carrier landing, scenario L, on the graph in lockstep with the carrier node
# (`graph_landing` and `landing`: the touchdown measured from the recording).
# Last, the controller on the nonlinear CFD aircraft (docs/nonlinear.md): the experiment
# (`python -m offline.cli nonlinear`, the `nonlinear` section: open-loop convergence,
# A and B +- disturbances, the offset sweep, on a 2-worker dask LocalCluster) and
# scenario A on the graph with the nonlinear plant in lockstep (`graph_nonlinear`); a
# model from a file has no nonlinear plant and skips that part, and on the 3-D wing
# (about an hour) it runs only with UAV_ROMPC_NONLINEAR_3D=1.
#   UAV_ROMPC_SKIP_GRAPH=1     the offline pipeline only (no graph run at all)
#   UAV_ROMPC_SKIP_REALTIME=1  the lockstep graph run, not the realtime one
#   UAV_ROMPC_SKIP_LANDING=1   no carrier landing (scenario L) on the graph
#   UAV_ROMPC_SKIP_NONLINEAR=1 no nonlinear experiment and no nonlinear graph run
#   UAV_ROMPC_NONLINEAR_3D=1   the nonlinear experiment and graph run on the 3-D wing too
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck source=scripts/setup_env.sh
source "$ROOT/scripts/setup_env.sh"
# One BLAS thread: the sparse solves are single-threaded anyway, and a threaded
# OpenBLAS slowed the complex LUs of the low-rank ADI 10-100x when the other core
# was busy (measured while developing the balanced truncation).
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"

OUT="out"
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
    case "${args[$i]}" in
    --out) OUT="${args[$((i + 1))]:-out}" ;;
    --out=*) OUT="${args[$i]#--out=}" ;;
    --spec | --spec=*) LTI=1 ;;
    esac
done

python -m offline.cli run "$@"
[ "${UAV_ROMPC_SKIP_GRAPH:-0}" = "1" ] && exit 0
if [ "${LTI:-0}" = 1 ]; then
    # a generic LTI plant (--model FILE --spec SPEC): the spec's scenario on the graph
    BUNDLE="$OUT/lti_controller_bundle.npz"
    read -r hash seconds < <(python -c 'import json,sys; r=json.load(open(sys.argv[1]))
print(r["meta"]["bundle_config_hash"] or "-", (r["scenario"] or {}).get("duration", "-"))' "$OUT/report.json")
    if [ "$hash" = - ]; then
        echo "run.sh: report in $OUT/report.md and $OUT/report.json (the spec has no" \
            "scenario: no controller bundle, no graph run)"
        exit 0
    fi
    "$ROOT/scripts/run_graph.sh" --bundle "$BUNDLE" --config-hash "$hash" --scenario spec \
        --mode lockstep --duration "$seconds" --disturbances on --out "$OUT"
    python -m offline.reports.graph_report --bag "$OUT/graph_spec_lockstep" --bundle "$BUNDLE" \
        --report "$OUT/report.json" --duration "$seconds" --draws uniform --mode lockstep >/dev/null
    if [ "${UAV_ROMPC_SKIP_REALTIME:-0}" != "1" ]; then
        "$ROOT/scripts/run_graph.sh" --bundle "$BUNDLE" --config-hash "$hash" --scenario spec \
            --mode realtime --duration "$seconds" --disturbances on --compose all --out "$OUT"
        python -m offline.reports.graph_report --bag "$OUT/graph_spec_realtime" \
            --bundle "$BUNDLE" --report "$OUT/report.json" --duration "$seconds" \
            --draws uniform --mode realtime --section graph_realtime >/dev/null
    fi
    echo "run.sh: report in $OUT/report.md and $OUT/report.json, controller bundle $BUNDLE"
    exit 0
fi

GRAPH_SECONDS=40
hash="$(python -c 'import json,sys; print(json.load(open(sys.argv[1]))["meta"]["bundle_config_hash"])' "$OUT/report.json")"
"$ROOT/scripts/run_graph.sh" --bundle "$OUT/controller_bundle.npz" --config-hash "$hash" \
    --scenario A --mode lockstep --duration "$GRAPH_SECONDS" --out "$OUT"
python -m offline.reports.graph_report --bag "$OUT/graph_A_lockstep" \
    --bundle "$OUT/controller_bundle.npz" --report "$OUT/report.json" \
    --scenario A --duration "$GRAPH_SECONDS" --mode lockstep >/dev/null

if [ "${UAV_ROMPC_SKIP_REALTIME:-0}" != "1" ]; then
    REALTIME_SECONDS=60
    # plant and uav_rompc nodes composed in one process (recorder apart), SCHED_FIFO
    # when the system permits it (a note otherwise): the configuration that met the
    # deadline and p99 targets (docs/benchmarks.md, "Graph performance")
    UAV_ROMPC_RT_PRIORITY="${UAV_ROMPC_RT_PRIORITY:-50}" \
        "$ROOT/scripts/run_graph.sh" --bundle "$OUT/controller_bundle.npz" --config-hash "$hash" \
        --scenario A --mode realtime --duration "$REALTIME_SECONDS" --disturbances on \
        --compose all --out "$OUT"
    python -m offline.reports.graph_report --bag "$OUT/graph_A_realtime" \
        --bundle "$OUT/controller_bundle.npz" --report "$OUT/report.json" \
        --scenario A --duration "$REALTIME_SECONDS" --draws uniform --mode realtime \
        --section graph_realtime >/dev/null
fi
if [ "${UAV_ROMPC_SKIP_LANDING:-0}" != "1" ]; then
    # scenario L: the carrier approach from half a nautical mile to touchdown on the
    # moving deck (sea state 5, light turbulence, the airwake; docs/landing.md), with the
    # carrier node, in lockstep; `graph_landing` and `landing` from the recording
    "$ROOT/scripts/run_graph.sh" --bundle "$OUT/controller_bundle.npz" --config-hash "$hash" \
        --scenario L --sea-state 5 --disturbances on --out "$OUT"
    python -m offline.reports.graph_report --bag "$OUT/graph_L_lockstep" \
        --bundle "$OUT/controller_bundle.npz" --report "$OUT/report.json" \
        --scenario L --sea-state 5 --draws uniform --mode lockstep \
        --section graph_landing >/dev/null
fi
if [ "${UAV_ROMPC_SKIP_NONLINEAR:-0}" != "1" ] && [ ! -f "$OUT/nonlinear_aircraft.npz" ]; then
    # written by the offline job for our CFD models (a model from a file has none)
    echo "run.sh: this model has no nonlinear plant: no nonlinear experiment or graph run"
elif [ "${UAV_ROMPC_SKIP_NONLINEAR:-0}" != "1" ] && [ "${UAV_ROMPC_NONLINEAR_3D:-0}" != "1" ] &&
    [ "$(python -c 'import sys; from rompc_core.bundle import bundle_schema
print(bundle_schema(sys.argv[1]))' "$OUT/nonlinear_aircraft.npz")" = "nonlinear-aircraft-3d/1" ]; then
    # the 3-D wing's nonlinear plant takes about 80 ms a substep (docs/nonlinear.md): its
    # experiment and graph run take most of an hour, so they are separate commands
    echo "run.sh: the 3-D wing's nonlinear experiment and graph run are separate commands" \
        "(docs/nonlinear.md): UAV_ROMPC_NONLINEAR_3D=1 ./run.sh, or" \
        "python -m offline.cli nonlinear --out $OUT"
elif [ "${UAV_ROMPC_SKIP_NONLINEAR:-0}" != "1" ]; then
    python -m offline.cli nonlinear --out "$OUT"
    "$ROOT/scripts/run_graph.sh" --bundle "$OUT/controller_bundle.npz" --config-hash "$hash" \
        --scenario A --mode lockstep --duration "$GRAPH_SECONDS" --plant nonlinear --out "$OUT"
    python -m offline.reports.graph_report --bag "$OUT/graph_A_lockstep_nonlinear" \
        --bundle "$OUT/controller_bundle.npz" --report "$OUT/report.json" \
        --scenario A --duration "$GRAPH_SECONDS" --mode lockstep --plant nonlinear \
        --section graph_nonlinear >/dev/null
fi
echo "run.sh: report in $OUT/report.md and $OUT/report.json"
