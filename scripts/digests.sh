#!/usr/bin/env bash
# Prints one rollout digest per scenario (presets x engines x modes, plus the settings
# that take other code paths). A refactoring that keeps behaviour keeps every line:
#   ./scripts/digests.sh > before.txt; (change); ./scripts/digests.sh | diff before.txt -
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
# DIGEST_SERVER: another build to compare with (default: this tree's release build).
BIN="${DIGEST_SERVER:-${CPGGYM_SERVER}}"
run() {
  local name="$1"; shift
  local out
  out="$("$BIN" rollout "$@" | python3 -c 'import json,sys; d=json.load(sys.stdin); print(d["mode"], d["steps"], repr(d["reward_sum"]), repr(d["fitness"]), d["digest"])')"
  printf '%-44s %s\n' "$name" "$out"
}
for preset in bioloid18-free bioloid18-rods4 bioloid18-rods2 bioloid8-arm bioloid18-arm; do
  for engine in rapier tree; do
    run "$preset/$engine/gait" --preset "$preset" --set "sim.engine=\"$engine\"" --set episode_seconds=4 --steps 2 --seed 3
    run "$preset/$engine/cpg" --preset "$preset" --set "sim.engine=\"$engine\"" --set 'mode="cpg"' --steps 60 --seed 5
  done
done
for engine in rapier tree; do
  run "fixed/$engine/cpg" --preset bioloid18-free --set "sim.engine=\"$engine\"" --set 'sim.support="fixed"' --set 'mode="cpg"' --steps 40 --seed 1
  run "unwelded8/$engine/cpg" --preset bioloid8-arm --set "sim.engine=\"$engine\"" --set sim.weld_uncontrolled=false --set 'mode="cpg"' --steps 40 --seed 2
  run "ideal-servo/$engine/cpg" --preset bioloid18-rods4 --set "sim.engine=\"$engine\"" --set 'servo="ideal"' --set 'mode="cpg"' --steps 40 --seed 4
  run "noise-dt/$engine/gait" --preset bioloid18-rods2 --set "sim.engine=\"$engine\"" --set reset_noise=0.05 --set sim.dt=0.002 --set episode_seconds=3 --steps 3 --seed 7
  run "full-genome/$engine/gait" --preset bioloid8-arm --set "sim.engine=\"$engine\"" --set 'genome="full"' --set 'fitness="gait"' --set episode_seconds=4 --steps 2 --seed 9
done
run "impulse/rapier/cpg" --preset bioloid18-rods4 --set 'sim.engine="rapier"' --set 'sim.joints="impulse"' --set 'mode="cpg"' --steps 20 --seed 6
run "self-collision/rapier/cpg" --preset bioloid18-free --set 'sim.engine="rapier"' --set sim.self_collision=true --set 'mode="cpg"' --steps 40 --seed 8
