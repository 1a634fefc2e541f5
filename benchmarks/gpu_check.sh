#!/usr/bin/env bash
# The GPU check: one call on a GPU machine that has PyTorch with CUDA, h5py, imageio and matplotlib but no
# simulators and no network. It times every algorithm's training step (state and pixels, fp32 and bf16), trains
# IHIQL on lift-barrier at Table 6's budget (15,000 x 256, 3 x 512, 512-unit image features) for as long as
# its time share allows, records the wall time (Table 7: 14 min on the authors' GPU) and exports the agent
# (float16, < 16 MB) to bring back for a CPU evaluation with eval/run_goals.py.
#
#   python benchmarks/gpu_bundle.py                  # here, once: gpu_bundle/ (diffusers wheel, lift-barrier data)
#   benchmarks/gpu_check.sh                          # there: the device tool's run, carrying gpu_bundle
#   benchmarks/gpu_check.sh --device cpu --tiny      # here: the same steps at tiny sizes (tests/test_gpu_check.py)
#
# Environment: PYTHON (default python3); RESULTS, the folder of what comes back (default $OUT/gpu_check when the
# device tool's $OUT is set, else runs/gpu_check): the log, the export, the run's metrics.csv, config.json and
# gpu_check.json; WORK, the run folders (default a fresh temporary folder); BUNDLE (default gpu_bundle);
# DATA (default $BUNDLE/lift-barrier.hdf5); IHIQL_SECONDS (the Table 6 run's time share, default 240);
# ALGOS (the algorithms timed, default all seven).
set -uo pipefail

DEVICE=cuda
TINY=0
while [ $# -gt 0 ]; do
  case "$1" in
    --device)
      [ $# -ge 2 ] && [ -n "$2" ] && [ "${2#-}" = "$2" ] \
        || { echo "gpu_check.sh: --device needs a value: cpu or cuda (see gpu_check.sh --help)" >&2; exit 2; }
      DEVICE=$2; shift 2 ;;
    --tiny) TINY=1; shift ;;
    -h|--help) sed -n '2,16p' "$0"; exit 0 ;;
    *) echo "gpu_check.sh: unknown argument $1 (use --device cpu|cuda, --tiny)" >&2; exit 2 ;;
  esac
done

cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
case "$PYTHON" in /*) ;; */*) PYTHON="$PWD/$PYTHON" ;; esac  # the benchmarks run from benchmarks/
BUNDLE=${BUNDLE:-gpu_bundle}
RESULTS=${RESULTS:-${OUT:+$OUT/gpu_check}}
RESULTS=${RESULTS:-runs/gpu_check}
ALGOS=${ALGOS:-gcmbc,icrl,ihiql,hiql_ctde,gcomiga,gcomar,dp}
IHIQL_SECONDS=${IHIQL_SECONDS:-240}
WORK=${WORK:-$(mktemp -d)}
mkdir -p "$RESULTS" "$WORK"
LOG="$RESULTS/gpu_check.log"
exec > >(tee "$LOG") 2>&1

section() { echo; echo "=== $* ($(date -u +%H:%M:%S)) ==="; }
FAILED=()  # a step that fails is named at the end (exit 1); the later steps still run
START=$(date +%s)

# The bundle's wheels (diffusers, for DP) go into a private folder; the project runs from this checkout.
SITE=$(mktemp -d)
if ls "$BUNDLE"/wheels/*.whl >/dev/null 2>&1; then
  "$PYTHON" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target "$SITE" "$BUNDLE"/wheels/*.whl \
    || echo "warning: the bundle's wheels did not install; DP will be skipped if diffusers is missing"
fi
export PYTHONPATH="$PWD:$SITE:${PYTHONPATH:-}"
export PYTHONWARNINGS=${PYTHONWARNINGS:-ignore}

section "machine"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
"$PYTHON" - "$DEVICE" <<'EOF'
import sys, torch, platform
device = sys.argv[1]
print(f"python {platform.python_version()}, torch {torch.__version__}, cuda available: {torch.cuda.is_available()}")
if device == "cuda":
    if not torch.cuda.is_available():
        sys.exit("gpu_check.sh: --device cuda but torch sees no CUDA device; use --device cpu")
    print(f"device: {torch.cuda.get_device_name(0)}, bf16 supported: {torch.cuda.is_bf16_supported()}")
try:
    import diffusers
    print(f"diffusers {diffusers.__version__}")
except ImportError:
    print("diffusers: missing (DP is skipped)")
EOF
[ $? -eq 0 ] || exit 2
if ! "$PYTHON" -c "import diffusers" 2>/dev/null; then ALGOS=$(echo "$ALGOS" | tr , '\n' | grep -vx dp | paste -sd,); fi

if [ "$TINY" = 1 ]; then
  SIZE=(--tiny --steps 1 --repeats 1)
  PIXELS=(--pixel-batches 8 --dp-batch 8)
  T6=(--steps 4 --batch-size 8 --hidden 16 --layers 1 --set encoder_dim=16 --save-every 2 --log-every 1)
  DATA=${DATA:-}
else
  SIZE=(--steps 20 --repeats 3)
  PIXELS=(--pixel-batches 256,64)
  T6=(--steps 15000 --batch-size 256 --hidden 512 --set encoder_dim=512 --save-every 500 --log-every 100)
  DATA=${DATA:-$BUNDLE/lift-barrier.hdf5}
fi

section "state training steps, Table 6 locomotion config (2x4 ant sizes), fp32 and bf16: $ALGOS"
(cd benchmarks && "$PYTHON" train_step.py --device "$DEVICE" --algos "$ALGOS" --precision fp32,bf16 "${SIZE[@]}") \
  || { echo "gpu_check.sh: state steps failed"; FAILED+=("state steps"); }

section "pixel training steps, Table 6 manipulation config, fp32 and bf16: $ALGOS"
(cd benchmarks && "$PYTHON" train_step.py --device "$DEVICE" --pixels --algos "$ALGOS" --precision fp32,bf16 "${SIZE[@]}" \
  "${PIXELS[@]}") || { echo "gpu_check.sh: pixel steps failed"; FAILED+=("pixel steps"); }

section "IHIQL on lift-barrier at Table 6's budget, bf16, at most ${IHIQL_SECONDS} s"
if [ -z "$DATA" ] || [ ! -f "$DATA" ]; then
  echo "no lift-barrier dataset at '${DATA}': build the bundle with python benchmarks/gpu_bundle.py (or set DATA)"
  exit 2
fi
RUN="$WORK/lb-ihiql-t6"
rm -rf "$RUN"
T0=$(date +%s)
timeout --signal=KILL "$IHIQL_SECONDS" "$PYTHON" -m mangobench.cli train --dataset "$DATA" --algo ihiql "${T6[@]}" \
  --precision bf16 --device "$DEVICE" --final-eval-episodes 0 --no-progress --out "$RUN"
CODE=$?
WALL=$(( $(date +%s) - T0 ))
[ -f "$RUN/metrics.csv" ] || { echo "gpu_check.sh: the IHIQL run logged nothing (exit $CODE)"; FAILED+=("IHIQL run"); }
"$PYTHON" - "$RUN" "$WALL" "$CODE" <<'EOF' || FAILED+=("IHIQL summary")
import csv, json, sys
run, wall, code = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
rows = list(csv.DictReader(open(f"{run}/metrics.csv")))
cfg = json.load(open(f"{run}/config.json"))
last = rows[-1]
step, train_s = int(last["step"]), float(last["train_wall_s"])
rate = step / train_s
full = cfg["steps"] / rate / 60
state = "finished" if code == 0 else f"stopped by its time share (exit {code})"
print(f"IHIQL Table 6: {state} at step {step} of {cfg['steps']}; {train_s:.0f} s of training, {wall:.0f} s with start-up; "
      f"{rate:.1f} steps/s -> the full {cfg['steps']} steps in {full:.1f} min (Table 7: 14 min)")
print("last losses: " + ", ".join(f"{k} {float(v):.3g}" for k, v in last.items() if k.endswith("loss")))
json.dump({"step": step, "steps": cfg["steps"], "train_wall_s": train_s, "steps_per_s": rate,
           "projected_full_min": full, "finished": code == 0}, open(f"{run}/gpu_check.json", "w"), indent=2)
EOF
cp "$RUN/metrics.csv" "$RESULTS/lb-ihiql-t6-metrics.csv"
cp "$RUN/config.json" "$RESULTS/lb-ihiql-t6-config.json"
cp "$RUN/gpu_check.json" "$RESULTS/gpu_check.json"
"$PYTHON" -m mangobench.cli export "$RUN" "$RESULTS/lb-ihiql-t6.pt" --overwrite || FAILED+=("export")  # a rerun replaces its results

section "the cost of --deterministic (IHIQL, same config, a short run each way)"
for det in "" "--deterministic"; do
  D="$WORK/lb-ihiql-det${det:+-on}"
  rm -rf "$D"
  SHORT=(--steps 200 --log-every 100 --save-every 200)
  [ "$TINY" = 1 ] && SHORT=(--steps 2 --log-every 1 --save-every 2)
  timeout --signal=KILL 90 "$PYTHON" -m mangobench.cli train --dataset "$DATA" --algo ihiql "${T6[@]}" "${SHORT[@]}" \
    --precision bf16 --device "$DEVICE" --final-eval-episodes 0 --no-progress --out "$D" $det >/dev/null
  "$PYTHON" -c "import csv,sys; r=list(csv.DictReader(open(sys.argv[1]+'/metrics.csv')))[-1]; \
print(f'{sys.argv[2] or \"default\"}: {float(r[\"steps_per_s\"]):.2f} steps/s (last logged interval)')" "$D" "$det" \
    || FAILED+=("deterministic${det:+ on}")
  rm -rf "$D"
done

section "done in $(( $(date +%s) - START )) s; results in $RESULTS (bring back $RESULTS/lb-ihiql-t6.pt and gpu_check.log)"
if [ ${#FAILED[@]} -gt 0 ]; then
  echo "gpu_check.sh: failed steps: ${FAILED[*]}"
  exit 1
fi
