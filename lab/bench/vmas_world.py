#!/usr/bin/env python3
"""The VMAS baseline of `lab bench --only world`: VMAS's `simple_spread` (the MPE cooperative
navigation scenario: agents spread over as many landmarks, agent-agent collisions), vectorised
over `--envs` environments (default 1024) on the CPU with one torch thread, continuous actions.

One vectorised step: a random action for every agent (`env.get_random_action`, uniform over the
agent's action range, for all environments at once), then `env.step` (physics, collisions,
observations, rewards of every agent in every environment). Every environment ends at
`--horizon` steps (VMAS's `max_steps`, default 200, the Rust world bench's episode length), all
at the same step, and is then reset with one vectorised `env.reset()` (inside the timed loop).

Figure: `vmas_env_steps_per_s` = envs x vectorised steps / wall seconds of the measured window,
the unit of the Rust bench's `world_env_steps_per_s` (one environment advanced by one step). The
window: a warm-up of S/4 wall seconds (at least one step), then vectorised steps until S wall
seconds have passed (at least 3); `vmas_step_ms` is the median of their durations.

Usage:
    vmas_world.py [--seconds S] [--envs 1024] [--agents 6] [--horizon 200]
        prints one JSON object with vmas_env_steps_per_s, vmas_version, torch_version

One thread: OMP_NUM_THREADS / MKL_NUM_THREADS set to 1 before torch is imported (unless already
set), `torch.set_num_threads(1)`, `torch.set_num_interop_threads(1)`.
"""

import argparse
import json
import os
import statistics
import sys
import time

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import torch  # noqa: E402

torch.set_num_threads(1)
torch.set_num_interop_threads(1)

import vmas  # noqa: E402

SCENARIO = "simple_spread"


def bench(args):
    env = vmas.make_env(SCENARIO, num_envs=args.envs, device="cpu", continuous_actions=True,
                        max_steps=args.horizon, seed=1, n_agents=args.agents)
    env.reset()
    state = {"steps": 0, "resets": 0}

    def step():
        actions = [env.get_random_action(agent) for agent in env.agents]
        _obs, _rew, dones, _info = env.step(actions)
        state["steps"] += 1
        if bool(dones.all()):
            env.reset()
            state["resets"] += 1

    start = time.perf_counter()
    step()
    while time.perf_counter() - start < args.seconds / 4:
        step()
    warm_steps, warm_resets = state["steps"], state["resets"]
    durations = []
    start = time.perf_counter()
    while True:
        t = time.perf_counter()
        step()
        now = time.perf_counter()
        durations.append(now - t)
        if now - start >= args.seconds and len(durations) >= 3:
            break
    elapsed = time.perf_counter() - start
    steps = state["steps"] - warm_steps
    return {
        "vmas_env_steps_per_s": args.envs * steps / elapsed,
        "vmas_step_ms": statistics.median(durations) * 1e3,
        "vmas_measured_steps": steps,
        "vmas_measured_resets": state["resets"] - warm_resets,
        "vmas_measured_wall_s": elapsed,
        "vmas_envs": args.envs,
        "vmas_agents": len(env.agents),
        "vmas_horizon_steps": args.horizon,
        "vmas_scenario": SCENARIO,
        "vmas_observation_len": int(env.reset()[0].shape[1]),
        "vmas_version": vmas.__version__,
        "torch_version": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "python_version": sys.version.split()[0],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="measured wall time, s")
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--agents", type=int, default=6)
    ap.add_argument("--horizon", type=int, default=200)
    args = ap.parse_args()
    if min(args.envs, args.agents, args.horizon) < 1:
        ap.error("--envs, --agents and --horizon must be at least 1")
    if args.seconds <= 0:
        ap.error("--seconds must be positive")
    json.dump(bench(args), sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
