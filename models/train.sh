#!/usr/bin/env bash
# Trains the shipped model from scratch and writes it to models/hmaac-n6 (models/README.md):
# the default HMAAC run for six UAVs at p = 0.3 (config/lab.toml, 2400 episodes, seed 12), its
# deployment export, its training curves, and its evaluation next to the random walk's on the
# 10 unseen test layouts. About 6 minutes on a 2-core machine (the learner's updates take the
# second core).
#
#   bash models/train.sh [RUN_DIR]     # RUN_DIR: the full run checkpoint (default target/model-run)
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
run="${1:-$root/target/model-run}"
model="$root/models/hmaac-n6"

cargo build --release --locked -p lab
lab="$root/target/release/lab"

rm -rf "$run"
"$lab" train --algo hmaac --agents 6 --loss 0.3 --seed 12 --out "$run"
"$lab" export --checkpoint "$run" --out "$model"
cp "$run/metrics.csv" "$run/validation.csv" "$run/training.png" "$model/"
"$lab" eval --checkpoint "$model" --loss 0.3 --episodes 10 --seed 777 --json > "$model/eval-test.json"
"$lab" eval --baseline random --agents 6 --loss 0.3 --episodes 10 --seed 777 --json \
  > "$model/eval-test-random.json"
cat "$model/eval-test.json" "$model/eval-test-random.json"
