#!/usr/bin/env bash
# Evolves the `evolved/` gaits of the gait corpus (data/corpus/corpus.toml): short GA runs
# at several CPG gains, in both of our engines, free-standing and on the support arm, some
# seeded with the uncoupled Table 1 network. Deterministic (fixed GA seeds): the same code
# writes the same files. The files in evolved/ were written in session 9, and the engines
# have changed since (the tree's solver in issue 16, its friction in session 14), so a rerun today
# evolves other gaits: the corpus keeps the recorded ones. About 15 CPU-minutes.
#
# `scripts/corpus.sh evolved` evolves the `evolved/` gaits, `scripts/corpus.sh robust` the
# `robust/` ones (session 15, below; about 10 CPU-minutes), `all` both. Each overwrites
# the recorded files of its set.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
GA="$CARGO_TARGET_DIR/release/cpggym-ga"
OUT=data/corpus/evolved
WORK="${CORPUS_WORK:-$(mktemp -d)}"
mkdir -p "$OUT" "$WORK"
evolve() { # name preset engine gain seed [extra args]
  local name=$1 preset=$2 engine=$3 gain=$4 seed=$5
  shift 5
  rm -rf "$WORK/$name"
  "$GA" evolve --preset "$preset" --engine "$engine" --set "gain=$gain" --population 16 --generations "${GENS:-8}" \
    --seed "$seed" --threads 0 --out "$WORK/$name" "$@" > "$WORK/$name.log"
  cp "$WORK/$name/best.json" "$OUT/$name.json"
  echo "$name: $(grep -o '"fitness": [-0-9.e]*' "$OUT/$name.json" | head -1)"
}
PART="${1:-}"
case "$PART" in evolved|robust|all) ;; *) echo "usage: scripts/corpus.sh evolved|robust|all" >&2; exit 2 ;; esac
if [ "$PART" != robust ]; then
for gain in 0.1 0.15 0.25; do
  for seed in 1 2; do
    evolve "free18-tree-g$gain-s$seed" bioloid18-free tree "$gain" "$seed"
    evolve "free18-tree-seeded-g$gain-s$seed" bioloid18-free tree "$gain" "$seed" --seed-genome docs/runs/zero-weights-18dof.json
  done
  evolve "free18-rapier-seeded-g$gain-s1" bioloid18-free rapier "$gain" 1 --seed-genome docs/runs/zero-weights-18dof.json
  evolve "arm8-tree-g$gain-s1" bioloid8-arm tree "$gain" 1
  evolve "arm8-rapier-g$gain-s1" bioloid8-arm rapier "$gain" 1
done
# Longer seeded runs, for gaits that stand: the corpus's distance agreement is measured
# on gaits that stand in both engines of a pair.
for gain in 0.1 0.15 0.2; do
  for seed in 1 2 3; do
    GENS=24 evolve "free18-tree-seeded-long-g$gain-s$seed" bioloid18-free tree "$gain" "$seed" --seed-genome docs/runs/zero-weights-18dof.json
  done
done
fi

# Gaits that do not sit on an edge in the engine they were evolved in (session 15): the GA
# around the uncoupled network, each genome scored by its worst of three worlds of ground
# friction drawn from [0.8, 1.2], in one engine only (so nothing selects for agreement
# between engines). Most GA bests above stand in one world only: an engine computed more
# finely (`fidelity --corpus-self`) moves 29-41 % of their distances past the corpus's
# tolerance, so agreement between engines on them is bounded by how they agree with
# themselves. Friction is the one world parameter MuJoCo's replay is given.
robust() { # name engine gain seed
  local name=$1 engine=$2 gain=$3 seed=$4
  rm -rf "$WORK/robust-$name"
  cat > "$WORK/robust-$name.toml" <<TOML
preset = "bioloid18-free"
seed_genomes = ["docs/runs/zero-weights-18dof.json"]
[env]
genome = "weights"
engine = "$engine"
gain = $gain
[env.randomise]
friction = [0.8, 1.2]
[ga]
population = 16
generations = 12
seed = $seed
[ga.robust]
engines = ["$engine"]
worlds = 3
score = "min"
TOML
  "$GA" evolve --config "$WORK/robust-$name.toml" --out "$WORK/robust-$name" > "$WORK/robust-$name.log"
  mkdir -p data/corpus/robust
  cp "$WORK/robust-$name/best.json" "data/corpus/robust/$name.json"
  echo "robust/$name: $(grep -o '"fitness": [-0-9.e]*' "data/corpus/robust/$name.json" | head -1)"
}
[ "$PART" = evolved ] && exit 0
for gain in 0.1 0.15 0.2; do
  for engine in tree rapier; do
    for seed in 1 2; do
      robust "free18-$engine-g$gain-s$seed" "$engine" "$gain" "$seed"
    done
  done
done
