#!/usr/bin/env bash
# Every benchmark, side by side in one run, printing figures (docs/benchmarks.md records
# them with the machine). Not part of the test suite: run it on a quiet machine.
#   ./scripts/bench.sh            # all
#   BENCH_GA_FULL=1 ./scripts/bench.sh   # also the report's full 30 x 70 experiment
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh >/dev/null
source scripts/env.sh
"$CPGGYM_VENV/bin/uv" pip install -q --python "$PY" mujoco==4.0.1 pybullet  # the pin of cpggym[mujoco]
BIN="$CARGO_TARGET_DIR/release"
OUT="${BENCH_OUT:-runs/bench}"
rm -rf "$OUT" && mkdir -p "$OUT"

echo "== machine"; nproc; grep -m1 'model name' /proc/cpuinfo; free -g | head -2
echo "== sim-bench (rapier and the tree, with MuJoCo and PyBullet on our URDF in 3 interleaved rounds)"
CPGGYM_PYTHON="$PY" "$BIN/cpggym-server" sim-bench --sweep --seconds 10 --rounds 3
echo "== GA evaluation and step_many on 1 and 2 cores (interleaved)"
"$PY" bench/cores.py --rounds 3
echo "== client benchmark"
"$PY" -m cpggym.bench --steps 2700
"$PY" -m cpggym.bench --ab --rounds 60 --steps 9000
echo "== GA: the report's experiment (18 DoF, rods4, 20 s episodes), 30 individuals"
GENS=3; [ "${BENCH_GA_FULL:-0}" = 1 ] && GENS=70
for engine in tree rapier; do
  /usr/bin/time -f "$engine wall %e s" "$BIN/cpggym-ga" evolve --preset bioloid18-rods4 --population 30 --generations "$GENS" --seed 1 \
    --engine "$engine" --out "$OUT/report-rods4-$engine"
  tail -1 "$OUT/report-rods4-$engine/history.csv"
done
echo "== GA: in-process against remote (gait-mode evaluations through cpggym-server)"
PORT="$("$PY" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
"$BIN/cpggym-server" serve --bind "tcp://127.0.0.1:$PORT" & SP=$!
trap 'kill $SP 2>/dev/null || true' EXIT
sleep 0.5
for mode in local remote; do
  EXTRA=""; [ $mode = remote ] && EXTRA="--endpoint tcp://127.0.0.1:$PORT"
  /usr/bin/time -f "$mode wall %e s" "$BIN/cpggym-ga" evolve --preset bioloid8-arm --population 16 --generations 4 \
    --set episode_seconds=10 --out "$OUT/ga-$mode" $EXTRA
done
