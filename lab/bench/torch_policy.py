#!/usr/bin/env python3
"""The PyTorch baseline of `lab bench --only policy`: the same UAV actor forward and the same
DDPG update round as the Rust learners, written the way a PyTorch 2 DDPG is usually written, on
the CPU with one thread.

Networks (the sizes `lab bench` passes, the Rust defaults):

- actor `mu(o, a_c)`: `nn.Sequential(Linear(obs + k, 256), ReLU(), Linear(256, 256), ReLU(),
  Linear(256, 256), ReLU(), Linear(256, 3))`, then tanh (kept apart so the actor loss can see
  the pre-activations, as the Rust actor's `actor_preact_l2` does);
- critic `Q(o, a)`: state branch `Linear(obs, 64), ReLU()`, action branch `Linear(3, 64),
  ReLU()`, concatenated, trunk `Linear(128, 256), ReLU(), Linear(256, 1)`.

Default `nn.Linear` initialisation, the last layers U(-3e-3, 3e-3) (DDPG), float32.

Figures:

- `torch_actor_forward_b1_us`: one batch-1 forward (`torch.cat([o, a_c])`, the actor, tanh) in
  `torch.inference_mode()` (entered once around the whole timing, not per call); median per call
  over samples of 64 calls.
- `torch_ddpg_update_round_ms` (unless `--actor-only`): `--agents` learners (default 6), each
  with its own networks, target copies, two `torch.optim.Adam`s (PyTorch defaults but the
  rates: 1e-3 actor, 5e-3 critic) and a replay of `--replay-rows` random rows; one round is one
  update per learner, one after the other: a minibatch of `--batch` rows drawn with replacement
  (`torch.randint` and one index), the critic step (`y = r + gamma (1 - done) Q'(o', mu'(o',
  a_c'))` under `torch.no_grad()`, MSE loss, backward, Adam), the actor step (`-Q(o, mu(o, a_c))`
  mean plus `1e-3 mean(z^2)` over the tanh pre-activations `z`, backward into the actor's
  parameters only, Adam), then the soft updates (`lerp_` with tau 0.01) of both targets; median
  over rounds. The Rust update also computes the global gradient norm of each step (no
  clipping); this one does not, which is in PyTorch's favour.

Usage:
    torch_policy.py [--seconds S] [--agents 6] [--batch 128] [sizes...] [--actor-only]
        prints one JSON object with torch_actor_forward_b1_us, torch_ddpg_update_round_ms (not
        with --actor-only), torch_version, torch_threads

Timing: a warm-up of S/4 wall seconds, then samples until S wall seconds have passed (at least
5); medians. One thread: OMP_NUM_THREADS / MKL_NUM_THREADS set to 1 before torch is imported
(unless already set), `torch.set_num_threads(1)`, `torch.set_num_interop_threads(1)`.
"""

import argparse
import copy
import json
import os
import statistics
import sys
import time

from bench_args import add_network_args, check_sizes

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import torch  # noqa: E402
from torch import nn  # noqa: E402

torch.set_num_threads(1)
torch.set_num_interop_threads(1)


def mlp(sizes, final_limit=None):
    """Linear/ReLU layers over `sizes`, no activation after the last Linear."""
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i + 2 < len(sizes):
            layers.append(nn.ReLU())
    if final_limit is not None:
        with torch.no_grad():
            layers[-1].weight.uniform_(-final_limit, final_limit)
            layers[-1].bias.uniform_(-final_limit, final_limit)
    return nn.Sequential(*layers)


class Actor(nn.Module):
    def __init__(self, obs, coord, hidden, action):
        super().__init__()
        self.net = mlp([obs + coord, *hidden, action], final_limit=3e-3)

    def preact(self, obs, coord):
        return self.net(torch.cat([obs, coord], dim=1))

    def forward(self, obs, coord):
        return torch.tanh(self.preact(obs, coord))


class Critic(nn.Module):
    def __init__(self, obs, action, state_hidden, action_hidden, trunk_hidden):
        super().__init__()
        self.state = nn.Sequential(mlp([obs, *state_hidden]), nn.ReLU())
        self.action = nn.Sequential(mlp([action, *action_hidden]), nn.ReLU())
        self.trunk = mlp([state_hidden[-1] + action_hidden[-1], *trunk_hidden, 1],
                         final_limit=3e-3)

    def forward(self, obs, action):
        cat = torch.cat([self.state(obs), self.action(action)], dim=1)
        return self.trunk(cat)[:, 0]


def frozen_copy(module):
    target = copy.deepcopy(module)
    for p in target.parameters():
        p.requires_grad_(False)
    return target


class Learner:
    def __init__(self, args, sizes):
        obs, coord, action, hidden, state_h, action_h, trunk_h = sizes
        self.actor = Actor(obs, coord, hidden, action)
        self.critic = Critic(obs, action, state_h, action_h, trunk_h)
        self.target_actor = frozen_copy(self.actor)
        self.target_critic = frozen_copy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=1e-3)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=5e-3)
        self.actor_params = list(self.actor.parameters())
        self.gamma, self.tau, self.preact_l2 = 0.95, 0.01, 1e-3
        width = 2 * obs + action + 2 * coord + 2
        self.replay = torch.rand(max(args.replay_rows, args.batch), width) * 2 - 1
        self.replay[:, -1] = 0.0
        self.cuts = [obs, action, coord, 1, obs, coord, 1]
        self.batch = args.batch

    def update(self):
        rows = self.replay[torch.randint(0, self.replay.shape[0], (self.batch,))]
        o, a, c, r, o2, c2, d = torch.split(rows, self.cuts, dim=1)
        r, d = r[:, 0], d[:, 0]
        with torch.no_grad():
            y = r + self.gamma * (1.0 - d) * self.target_critic(o2, self.target_actor(o2, c2))
        critic_loss = torch.mean((self.critic(o, a) - y) ** 2)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        z = self.actor.preact(o, c)
        actor_loss = -self.critic(o, torch.tanh(z)).mean() + self.preact_l2 * torch.mean(z * z)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward(inputs=self.actor_params)
        self.actor_opt.step()
        with torch.no_grad():
            for online, target in ((self.actor, self.target_actor),
                                   (self.critic, self.target_critic)):
                for p, tp in zip(online.parameters(), target.parameters()):
                    tp.lerp_(p, self.tau)


def median_us(fn, reps, seconds):
    """Median per-call time (us) over samples of `reps` calls, after a warm-up of seconds/4."""
    end = time.perf_counter() + seconds / 4
    fn()
    while time.perf_counter() < end:
        fn()
    samples = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(samples) < 5:
        t = time.perf_counter()
        for _ in range(reps):
            fn()
        samples.append((time.perf_counter() - t) * 1e6 / reps)
    return statistics.median(samples), len(samples)


def widths(text):
    return [int(x) for x in text.split(",")]


def bench(args):
    torch.manual_seed(1)
    sizes = (args.obs_dim, args.coord_dim, args.action_dim, widths(args.actor_hidden),
             widths(args.critic_state_hidden), widths(args.critic_action_hidden),
             widths(args.critic_hidden))
    obs, coord, action, hidden = sizes[:4]
    actor = Actor(obs, coord, hidden, action)
    actor.eval()
    o1 = torch.rand(1, obs) * 2 - 1
    c1 = torch.rand(1, coord) * 2 - 1

    # one inference_mode context around the whole timing (as around an inference loop), so its
    # entry and exit are not charged to every call
    with torch.inference_mode():
        forward_us, forward_samples = median_us(lambda: actor(o1, c1), 64, args.seconds)
    out = {
        "torch_actor_forward_b1_us": forward_us,
        "torch_actor_forward_samples": forward_samples,
        "torch_actor_input_dim": obs + coord,
    }
    if not args.actor_only:
        learners = [Learner(args, sizes) for _ in range(args.agents)]

        def round_():
            for learner in learners:
                learner.update()

        round_us, rounds = median_us(round_, 1, args.seconds)
        out.update({
            "torch_ddpg_update_round_ms": round_us / 1e3,
            "torch_ddpg_update_rounds": rounds,
            "torch_agents": args.agents,
            "torch_batch": args.batch,
        })
    out.update({
        "torch_version": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "python_version": sys.version.split()[0],
    })
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_network_args(ap, obs_dim=155)
    ap.add_argument("--actor-only", action="store_true", help="skip the update round")
    args = ap.parse_args()
    check_sizes(ap, args)
    json.dump(bench(args), sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
