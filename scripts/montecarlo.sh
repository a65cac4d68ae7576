#!/usr/bin/env bash
# The guarantee campaign (docs/montecarlo.md) in one command, from a fresh clone: set up
# the environment (the first call installs it), build the default controller bundle
# (the offline pipeline, cached by its inputs and the code that produced them), then fly
# 1,108 runs of each of scenarios A and B on a dask LocalCluster and check the
# guarantee. Writes montecarlo.json/.md/_margins.png into out/ (another folder with
# --out DIR); --gains lqr|optimised builds the bundle with that gain design
# (control.gain_design, docs/synthesis.md §7; default: the configuration's, LQR);
# --cfd-model section2d|wing3d builds it on that CFD model (cfd.model; default the 3-D
# wing; the committed campaigns of docs/montecarlo.md are the 2-D section's); the
# other arguments go to `python -m offline.cli montecarlo`, e.g.
#   scripts/montecarlo.sh --workers 8
#   scripts/montecarlo.sh --scheduler tcp://10.0.0.5:8786
#   scripts/montecarlo.sh --gains optimised --out out/mc_optimised
# Exit code: 0 when the guarantee held in every run, 1 when it did not, 2 for bad input.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/setup_env.sh
source "$ROOT/scripts/setup_env.sh"
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
cd "$ROOT"

OUT="out"
GAINS=()
MODEL=()
args=()
while [ $# -gt 0 ]; do
    case "$1" in
    --cfd-model | --cfd-model=*)
        if [ "$1" = --cfd-model ]; then value="${2:-}" && shift; else value="${1#--cfd-model=}"; fi
        case "$value" in
        section2d | wing3d) MODEL=(--set "cfd.model=$value") ;;
        *)
            echo "montecarlo.sh: --cfd-model expects section2d or wing3d, got '$value'" >&2
            exit 2
            ;;
        esac
        ;;
    --gains | --gains=*)
        if [ "$1" = --gains ]; then value="${2:-}" && shift; else value="${1#--gains=}"; fi
        case "$value" in
        lqr | optimised) GAINS=(--set "control.gain_design=$value") ;;
        *)
            echo "montecarlo.sh: --gains expects lqr or optimised, got '$value'" >&2
            exit 2
            ;;
        esac
        ;;
    *) args+=("$1") ;;
    esac
    shift
done
for ((i = 0; i < ${#args[@]}; i++)); do
    case "${args[$i]}" in
    --out) OUT="${args[$((i + 1))]:-out}" ;;
    --out=*) OUT="${args[$i]#--out=}" ;;
    --bundle | --bundle=*)
        echo "montecarlo.sh: flies the default bundle it builds; for another bundle run" \
            "python -m offline.cli montecarlo --bundle FILE" >&2
        exit 2
        ;;
    esac
done

python -m offline.cli run --out "$OUT" --quick "${MODEL[@]}" "${GAINS[@]}"
python -m offline.cli montecarlo --bundle "$OUT/controller_bundle.npz" --out "$OUT" "${args[@]}"
