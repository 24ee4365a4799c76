#!/usr/bin/env bash
# Trains the any-team-size model from scratch and writes it to models/hmaac-set-n6
# (models/README.md): the default HMAAC run for six UAVs at p = 0.3 with the set mu_h
# (config/lab.toml plus `high_level = "set"` under [net], 2400 episodes, seed 12), its
# deployment export (one shared actor and the set mu_h: it flies any N), its training curves,
# and its evaluation at N = 3, 6, 12 and 25 next to the random walk's on the 10 unseen test
# layouts. About 11 minutes on a 2-core machine.
#
#   bash models/train-set.sh [RUN_DIR]     # RUN_DIR: the full run checkpoint (default target/model-set-run)
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
run="${1:-$root/target/model-set-run}"
model="$root/models/hmaac-set-n6"
config="$root/target/lab-set.toml"

cargo build --release --locked -p lab
lab="$root/target/release/lab"
sed 's/^\[net\]$/[net]\nhigh_level = "set"/' config/lab.toml > "$config"
grep -q '^high_level = "set"$' "$config"

rm -rf "$run"
"$lab" --config "$config" train --algo hmaac --agents 6 --loss 0.3 --seed 12 --out "$run"
"$lab" --config "$config" export --checkpoint "$run" --out "$model"
cp "$run/metrics.csv" "$run/validation.csv" "$run/training.png" "$model/"
for n in 3 6 12 25; do
  for h in 100 200; do
    "$lab" --config "$config" eval --checkpoint "$model" --agents "$n" --loss 0.3 \
      --episodes 10 --seed 777 --horizon "$h" --json > "$model/eval-test-n$n-h$h.json"
    "$lab" eval --baseline random --agents "$n" --loss 0.3 --episodes 10 --seed 777 \
      --horizon "$h" --json > "$model/eval-test-random-n$n-h$h.json"
  done
done
python3 - "$model" <<'PY'
import json, sys
model = sys.argv[1]
print("| N | this model, explored at 100 / 200, collisions | random walk |")
print("|---|---|---|")
for n in (3, 6, 12, 25):
    row = []
    for kind in ("", "random-"):
        a = json.load(open(f"{model}/eval-test-{kind}n{n}-h100.json"))
        b = json.load(open(f"{model}/eval-test-{kind}n{n}-h200.json"))
        row.append(f"{a['explored_mean']:.1f} / {b['explored_mean']:.1f}, {b['collisions_mean']:.1f}")
    print(f"| {n} | {row[0]} | {row[1]} |")
PY
