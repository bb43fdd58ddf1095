#!/usr/bin/env bash
# GPU check of the training path, in one short run (at most 7.5 minutes: the steps'
# timeouts add up to 450 s):
#
#   bash benchmarks/device_check.sh [--device cuda|cpu] [--out DIR] [--dry-run] [--tiny]
#
# 1. what torch sees (version, CUDA, the device's name and memory);
# 2. benchmarks/policy_speed.py on the device: training snapshots/s of every network
#    (batches of 16 team snapshots, 240 robots), team inference latency;
# 3. one slice of a paper-preset Table I cell: a complex-random data set with the paper
#    preset's scene (15 robots, 30 obstacles; SNAPSHOTS snapshots, the paper's 10 000 by
#    default), then `mrpp train` of GeoGNN at 2 hops for 2 epochs x ITERATIONS iterations
#    with the paper's batch of 16, float32 and then with --amp on; the training
#    snapshots/s of the second epoch (the first warms up cudnn.benchmark) from
#    metrics.csv;
# 4. DIR/summary.json with every figure and each step's exit status.
#
# --dry-run prints the commands without running them; --device cpu --tiny runs the same
# steps at toy sizes on a CPU (a check of the script itself). Every step has its own
# timeout, so one that hangs cannot use the others' time; a failed step is recorded and
# the next one still runs. The package never needs a GPU: this script only measures.
#
# Environment: SNAPSHOTS, ITERATIONS, WORKERS (data generation processes), LOADER_WORKERS
# override the sizes; PYTHON the interpreter (default python).
set -uo pipefail

DEVICE=cuda
OUT=${OUT:-/tmp/mrpp-device-check}
DRY=0
TINY=0
while [ $# -gt 0 ]; do
  case "$1" in
    --device) DEVICE="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --dry-run) DRY=1; shift ;;
    --tiny) TINY=1; shift ;;
    -h|--help) sed -n '2,22p' "$0"; exit 0 ;;
    *) echo "device_check.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
case "$DEVICE" in
  cpu|cuda|cuda:*) ;;
  *) echo "device_check.sh: --device must be cpu or cuda[:i], got '$DEVICE'" >&2; exit 2 ;;
esac

ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT"
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
PY=${PYTHON:-python}
CORES=$(nproc 2>/dev/null || echo 2)
if [ "$TINY" = 1 ]; then
  SNAPSHOTS=${SNAPSHOTS:-64}; ITERATIONS=${ITERATIONS:-3}; POLICY_STEPS=1
  ENV_ARGS=(--env n_robots=5 --env n_obstacles=10)
else
  SNAPSHOTS=${SNAPSHOTS:-10000}; ITERATIONS=${ITERATIONS:-300}; POLICY_STEPS=20
  ENV_ARGS=(--env n_robots=15 --env n_obstacles=30)
fi
WORKERS=${WORKERS:-$CORES}
LOADER_WORKERS=${LOADER_WORKERS:-$(( CORES > 8 ? 4 : 0 ))}
mkdir -p "$OUT"
STATUS="$OUT/status.txt"
: > "$STATUS"

step() {  # step NAME TIMEOUT_S COMMAND...: run (or print) one step, record its status
  local name=$1 limit=$2; shift 2
  echo "+ [$name, <= ${limit}s] $*"
  if [ "$DRY" = 1 ]; then echo "$name dry-run" >> "$STATUS"; return 0; fi
  local start=$SECONDS
  timeout "$limit" "$@" > "$OUT/$name.log" 2>&1
  local rc=$?
  echo "$name rc=$rc $(( SECONDS - start ))s" >> "$STATUS"
  echo "  rc=$rc in $(( SECONDS - start )) s (log: $OUT/$name.log)"
  tail -n 3 "$OUT/$name.log" | sed 's/^/  | /'
  return 0
}

step environment 30 "$PY" -c "
import torch
print('torch', torch.__version__, 'cuda', torch.version.cuda, 'available', torch.cuda.is_available())
if torch.cuda.is_available():
    p = torch.cuda.get_device_properties(0)
    print('device', p.name, round(p.total_memory / 2**30, 1), 'GiB')
"
step policy_speed 150 "$PY" benchmarks/policy_speed.py --device "$DEVICE" \
  --steps "$POLICY_STEPS" --json "$OUT/policy_speed.json"
rm -rf "$OUT/data"
step generate 90 "$PY" -m mrpp_agents.cli generate --dataset complex-random \
  --snapshots "$SNAPSHOTS" --out "$OUT/data" --workers "$WORKERS" "${ENV_ARGS[@]}"
for AMP in off on; do
  rm -rf "$OUT/train_amp_$AMP"
  step "train_amp_$AMP" 90 "$PY" -m mrpp_agents.cli train --model geognn --hops 2 \
    --data "$OUT/data" --out "$OUT/train_amp_$AMP" --device "$DEVICE" --amp "$AMP" \
    --epochs 2 --iterations "$ITERATIONS" --batch-size 16 --workers "$LOADER_WORKERS"
done

[ "$DRY" = 1 ] && { echo "dry run: nothing measured"; exit 0; }
"$PY" - "$OUT" <<'EOF'
import csv, json, sys
from pathlib import Path
out = Path(sys.argv[1])
summary = {"status": (out / "status.txt").read_text().split("\n")[:-1]}
env = (out / "environment.log")
summary["environment"] = env.read_text().splitlines() if env.exists() else None
speed = out / "policy_speed.json"
if speed.exists():
    figures = json.loads(speed.read_text()).get("figures", [])
    summary["training_snapshots_per_s"] = {
        f["subject"]: f["value"] for f in figures if f["quantity"] == "training snapshots/s"
    }
for amp in ("off", "on"):
    metrics = out / f"train_amp_{amp}" / "metrics.csv"
    if metrics.exists():
        rows = list(csv.DictReader(metrics.read_text().splitlines()))
        cfg = json.loads((out / f"train_amp_{amp}" / "config.json").read_text())["training"]
        last = rows[-1]
        summary[f"geognn_2hops_amp_{amp}"] = {
            "snapshots_per_s_last_epoch": cfg["iterations"] * cfg["batch_size"] / float(last["seconds"]),
            "epoch_seconds": [float(r["seconds"]) for r in rows],
            "val_accuracy": float(last["val_accuracy"]),
        }
(out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
print(json.dumps(summary, indent=2))
EOF
