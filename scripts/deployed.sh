#!/usr/bin/env bash
# The deployed swarm over several layouts: one `lab swarm` episode per seed (layout test:S, or
# the --layouts set), then the mean explored cells and collisions. Used for the learner log's
# deployed figures (docs/learner-log.md).
#
#   bash scripts/deployed.sh [SEEDS] [extra lab swarm args...]
#   bash scripts/deployed.sh 10                                   # S = 0..9, the shipped model
#   bash scripts/deployed.sh 10 --layouts validation --checkpoint D
#
# Run it on a quiet machine: sitl paces the simulation on the wall clock (speed 5).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
seeds="${1:-10}"
shift || true
lab="$root/target/release/lab"
[ -x "$lab" ] || cargo build --release --locked -p lab -p sitl -p onboard -p groundstation
out="$(mktemp -d)"
for s in $(seq 0 $((seeds - 1))); do
  "$lab" swarm --vehicles 6 --loss 0.3 --json --seed "$s" --out "$out/s$s" "$@" > "$out/s$s.json"
done
python3 - "$out" "$seeds" <<'PY'
import json, sys, statistics as st
out, n = sys.argv[1], int(sys.argv[2])
rows = [json.load(open(f"{out}/s{s}.json")) for s in range(n)]
ex = [r["explored"] for r in rows]
co = [r["collisions"] for r in rows]
print(json.dumps({"explored_mean": st.mean(ex), "explored": ex,
                  "collisions_mean": st.mean(co), "collisions": co, "out": out}))
PY
