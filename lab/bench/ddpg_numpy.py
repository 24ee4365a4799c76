#!/usr/bin/env python3
"""The NumPy baseline of `lab bench --only policy`: the same UAV actor forward and the same DDPG
update as the Rust learners (policy::Actor, policy::Critic, policy::learner::UavLearner), written
again with float32 NumPy arrays.

Networks (the Rust ones, same PyTorch-style tensors `W [out, in]`, `b [out]`, `y = x W^T + b`):

- actor `mu(o, a_c)`: input `[o | a_c]` (151 + 8), ReLU hidden layers (256, 256, 256), tanh
  output (3);
- critic `Q(o, a)`: state branch `relu(o W_s^T + b_s)` (64), action branch `relu(a W_a^T + b_a)`
  (64), concatenated, trunk ReLU (256), scalar output.

Every network keeps its parameters in one flat float32 vector (the tensors are views into it), as
the Rust side does, so Adam and the soft updates are one vectorised expression per network.

One DDPG update (UavLearner::update): draw a minibatch of 128 rows from a replay of stored rows
(with replacement); critic step: `y = r + gamma (1 - done) Q'(o', mu'(o', a_c'))`, loss
`mean (Q(o, a) - y)^2`, backprop, Adam (PyTorch semantics, bias corrections in float64 as in
policy::Adam, the global gradient norm computed every step); actor step: `a = mu(o, a_c)`,
`dQ/da` through the *updated* critic, `dL/da = -dQ/da / n`, backprop, Adam; then the soft
updates `theta' <- tau theta + (1 - tau) theta'` of both targets. Defaults are the Rust
NetConfig's: lr 1e-3 (actor), 5e-3 (critic), betas 0.9/0.999, eps 1e-8, gamma 0.95, tau 0.01,
actor_preact_l2 1e-3 (the actor loss adds it times mean(z^2) over the tanh pre-activations z),
no gradient clipping.

Usage:
    ddpg_numpy.py [--seconds S] [--agents 6] [--batch 128] [sizes...]
        prints one JSON object with numpy_actor_forward_b1_us (median per call of the batch-1
        actor forward) and numpy_ddpg_update_round_ms (median time for every agent to do one
        update, one after the other)
    ddpg_numpy.py --parity < case.json
        reads networks, a minibatch and hyper-parameters (from lab's parity test), runs the
        batch-1 forward and one update on exactly that minibatch, prints the results as JSON

Timing: a warm-up of S/4 wall seconds, then samples until S wall seconds have passed; medians.
BLAS is limited to one thread (OPENBLAS_NUM_THREADS etc. set to 1 before NumPy is imported, unless
already set), so the figure is one core's, like the Rust side's.
"""

import argparse
import json
import os
import sys
import time

from bench_args import add_network_args, check_sizes

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

F32 = np.float32


class Net:
    """Flat float32 parameters with named tensor views; `layers` groups (W, b) pairs by branch."""

    def __init__(self, specs):
        """`specs`: list of (name, shape) in storage order."""
        total = sum(int(np.prod(s)) for _, s in specs)
        self.flat = np.zeros(total, dtype=F32)
        self.names = [n for n, _ in specs]
        self.shapes = [tuple(s) for _, s in specs]
        self.tensors = {}
        off = 0
        for name, shape in specs:
            n = int(np.prod(shape))
            self.tensors[name] = self.flat[off:off + n].reshape(shape)
            off += n

    def layers(self, prefix):
        """[(W, b), ...] of the tensors named `prefix<i>.weight` / `.bias`, in storage order."""
        out = []
        for name in self.names:
            if name.startswith(prefix) and name.endswith(".weight"):
                rest = name[len(prefix):-len(".weight")]
                if rest.isdigit():
                    out.append((self.tensors[name], self.tensors[name[:-len("weight")] + "bias"]))
        return out

    def grad_views(self, flat):
        """The same tensor views over another flat buffer (gradients)."""
        views = {}
        off = 0
        for name, shape in zip(self.names, self.shapes):
            n = int(np.prod(shape))
            views[name] = flat[off:off + n].reshape(shape)
            off += n
        return views

    def copy(self):
        other = Net(list(zip(self.names, self.shapes)))
        other.flat[:] = self.flat
        return other


def mlp_specs(prefix, sizes):
    """Tensor specs of an MLP with PyTorch nn.Sequential names (Linear at even indices)."""
    specs = []
    for i in range(len(sizes) - 1):
        specs.append((f"{prefix}{2 * i}.weight", (sizes[i + 1], sizes[i])))
        specs.append((f"{prefix}{2 * i}.bias", (sizes[i + 1],)))
    return specs


def actor_specs(obs, coord, hidden, action):
    return mlp_specs("", [obs + coord, *hidden, action])


def critic_specs(obs, action, state_hidden, action_hidden, trunk_hidden):
    return (mlp_specs("state.", [obs, *state_hidden])
            + mlp_specs("action.", [action, *action_hidden])
            + mlp_specs("trunk.", [state_hidden[-1] + action_hidden[-1], *trunk_hidden, 1]))


def init_torch(net, final_weight, rng, final_limit=3e-3):
    """PyTorch nn.Linear init, the layer `final_weight` U(-3e-3, 3e-3) (DDPG)."""
    for name in net.names:
        if name.endswith(".weight"):
            w = net.tensors[name]
            b = net.tensors[name[:-len("weight")] + "bias"]
            limit = final_limit if name == final_weight else 1.0 / np.sqrt(w.shape[1])
            w[...] = rng.uniform(-limit, limit, size=w.shape).astype(F32)
            b[...] = rng.uniform(-limit, limit, size=b.shape).astype(F32)


# ----- forward / backward -----

def mlp_forward(layers, x, output):
    """Activations [x, a1, ..., y]; hidden layers ReLU, the last `output` ('tanh', 'relu', 'id')."""
    acts = [x]
    for i, (w, b) in enumerate(layers):
        z = acts[-1] @ w.T + b
        kind = output if i + 1 == len(layers) else "relu"
        if kind == "relu":
            z = np.maximum(z, F32(0.0))
        elif kind == "tanh":
            z = np.tanh(z)
        acts.append(z)
    return acts


def mlp_backward(layers, acts, dy, output, grads=None, want_input=False, preact_l2=0.0):
    """Backprop `dy` (dL/d output) plus `preact_l2 * mean(z^2)` over the output pre-activations
    `z`; adds dW, db into `grads` [(gW, gb), ...] when given."""
    d = dy
    for i in range(len(layers) - 1, -1, -1):
        w, _ = layers[i]
        y = acts[i + 1]
        kind = output if i + 1 == len(layers) else "relu"
        if kind == "relu":
            d = d * (y > 0)
        elif kind == "tanh":
            d = d * (F32(1.0) - y * y)
        if i + 1 == len(layers) and preact_l2 != 0.0:
            if kind == "tanh":
                eps = np.finfo(np.float32).eps
                yc = np.clip(y, F32(-1.0) + eps, F32(1.0) - eps)
                z = F32(0.5) * np.log((F32(1.0) + yc) / (F32(1.0) - yc))
            else:
                z = y
            d = d + F32(2.0 * preact_l2 / d.size) * z
        if grads is not None:
            gw, gb = grads[i]
            gw += d.T @ acts[i]
            gb += d.sum(axis=0)
        if i > 0 or want_input:
            d = d @ w
    return d


class Actor:
    def __init__(self, net):
        self.net = net
        self.layers = net.layers("")

    def forward(self, obs, coord):
        self.acts = mlp_forward(self.layers, np.concatenate([obs, coord], axis=1), "tanh")
        return self.acts[-1]

    def backward(self, d_action, grad_flat, preact_l2=0.0):
        g = self.net.grad_views(grad_flat)
        grads = [(g[n], g[n[:-len("weight")] + "bias"]) for n in self.net.names
                 if n.endswith(".weight")]
        mlp_backward(self.layers, self.acts, d_action, "tanh", grads, preact_l2=preact_l2)


class Critic:
    def __init__(self, net):
        self.net = net
        self.state = net.layers("state.")
        self.action = net.layers("action.")
        self.trunk = net.layers("trunk.")
        self.split = self.state[-1][0].shape[0]

    def forward(self, obs, action):
        self.s_acts = mlp_forward(self.state, obs, "relu")
        self.a_acts = mlp_forward(self.action, action, "relu")
        cat = np.concatenate([self.s_acts[-1], self.a_acts[-1]], axis=1)
        self.t_acts = mlp_forward(self.trunk, cat, "id")
        return self.t_acts[-1][:, 0]

    def _grads(self, grad_flat, prefix):
        g = self.net.grad_views(grad_flat)
        return [(g[n], g[n[:-len("weight")] + "bias"]) for n in self.net.names
                if n.startswith(prefix) and n.endswith(".weight")]

    def backward_params(self, dq, grad_flat):
        d_cat = mlp_backward(self.trunk, self.t_acts, dq[:, None], "id",
                             self._grads(grad_flat, "trunk."), want_input=True)
        mlp_backward(self.state, self.s_acts, d_cat[:, :self.split], "relu",
                     self._grads(grad_flat, "state."))
        mlp_backward(self.action, self.a_acts, d_cat[:, self.split:], "relu",
                     self._grads(grad_flat, "action."))

    def action_gradient(self):
        """dQ/da of the last forward (no parameter gradients)."""
        ones = np.ones((self.t_acts[0].shape[0], 1), dtype=F32)
        d_cat = mlp_backward(self.trunk, self.t_acts, ones, "id", want_input=True)
        return mlp_backward(self.action, self.a_acts, d_cat[:, self.split:], "relu",
                            want_input=True)


class Adam:
    """policy::Adam: PyTorch semantics, bias corrections in float64, no clipping."""

    def __init__(self, n, lr, beta1=0.9, beta2=0.999, eps=1e-8):
        self.m = np.zeros(n, dtype=F32)
        self.v = np.zeros(n, dtype=F32)
        self.t = 0
        self.lr, self.b1, self.b2, self.eps = lr, F32(beta1), F32(beta2), F32(eps)

    def step(self, params, g):
        norm = float(np.sqrt(np.dot(g.astype(np.float64), g.astype(np.float64))))
        if not np.isfinite(norm):
            return norm
        self.t += 1
        bc1 = 1.0 - float(np.float64(self.b1)) ** self.t
        bc2 = 1.0 - float(np.float64(self.b2)) ** self.t
        step_size = F32(float(np.float32(self.lr)) / bc1)
        inv_sqrt_bc2 = F32(1.0 / np.sqrt(bc2))
        self.m *= self.b1
        self.m += (F32(1.0) - self.b1) * g
        self.v *= self.b2
        self.v += (F32(1.0) - self.b2) * g * g
        params -= step_size * self.m / (np.sqrt(self.v) * inv_sqrt_bc2 + self.eps)
        return norm


def soft_update(target, online, tau):
    target.flat[:] = F32(tau) * online.flat + (F32(1.0) - F32(tau)) * target.flat


class Learner:
    """UavLearner's update: networks, targets, Adams, gradient buffers, a replay of rows."""

    def __init__(self, actor_net, critic_net, hp):
        self.actor = Actor(actor_net)
        self.critic = Critic(critic_net)
        self.target_actor = Actor(actor_net.copy())
        self.target_critic = Critic(critic_net.copy())
        self.actor_adam = Adam(actor_net.flat.size, hp["actor_lr"], hp["beta1"], hp["beta2"],
                               hp["eps"])
        self.critic_adam = Adam(critic_net.flat.size, hp["critic_lr"], hp["beta1"], hp["beta2"],
                                hp["eps"])
        self.actor_grad = np.zeros_like(actor_net.flat)
        self.critic_grad = np.zeros_like(critic_net.flat)
        self.gamma, self.tau = F32(hp["gamma"]), hp["tau"]
        self.preact_l2 = hp["actor_preact_l2"]

    def update(self, b):
        """One update on minibatch `b` (dict of arrays); returns (critic loss, mean Q)."""
        n = b["obs"].shape[0]
        next_a = self.target_actor.forward(b["next_obs"], b["next_coord"])
        next_q = self.target_critic.forward(b["next_obs"], next_a)
        y = b["reward"] + self.gamma * (F32(1.0) - b["done"]) * next_q
        q = self.critic.forward(b["obs"], b["action"])
        e = q - y
        loss = float(np.mean(e.astype(np.float64) ** 2))
        self.critic_grad.fill(0.0)
        self.critic.backward_params(F32(2.0) * e * F32(1.0 / n), self.critic_grad)
        self.critic_adam.step(self.critic.net.flat, self.critic_grad)
        a = self.actor.forward(b["obs"], b["coord"])
        q_pi = self.critic.forward(b["obs"], a)
        mean_q = float(np.mean(q_pi.astype(np.float64)))
        dq_da = self.critic.action_gradient()
        self.actor_grad.fill(0.0)
        self.actor.backward(-dq_da * F32(1.0 / n), self.actor_grad, self.preact_l2)
        self.actor_adam.step(self.actor.net.flat, self.actor_grad)
        soft_update(self.target_actor.net, self.actor.net, self.tau)
        soft_update(self.target_critic.net, self.critic.net, self.tau)
        return loss, mean_q


class Replay:
    """Rows `[o | a | a_c | r | o' | a_c' | done]` as policy::ReplayBuffer stores them."""

    def __init__(self, rows, obs, action, coord, rng):
        self.dims = (obs, action, coord)
        w = 2 * obs + action + 2 * coord + 2
        self.data = rng.uniform(-1, 1, size=(rows, w)).astype(F32)
        self.data[:, -1] = 0.0
        self.rng = rng

    def sample(self, n):
        obs, action, coord = self.dims
        rows = self.data[self.rng.integers(0, self.data.shape[0], size=n)]
        cuts = np.cumsum([obs, action, coord, 1, obs, coord])
        o, a, c, r, o2, c2, d = np.split(rows, cuts, axis=1)
        return {"obs": o, "action": a, "coord": c, "reward": r[:, 0], "next_obs": o2,
                "next_coord": c2, "done": d[:, 0]}


DEFAULT_HP = {"actor_lr": 1e-3, "critic_lr": 5e-3, "beta1": 0.9, "beta2": 0.999, "eps": 1e-8,
              "gamma": 0.95, "tau": 0.01, "actor_preact_l2": 1e-3}


def median_us(fn, reps, seconds):
    """Median per-call time (us) over samples of `reps` calls, after a warm-up of seconds/4."""
    end = time.perf_counter() + seconds / 4
    while time.perf_counter() < end:
        fn()
    samples = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(samples) < 5:
        t = time.perf_counter()
        for _ in range(reps):
            fn()
        samples.append((time.perf_counter() - t) * 1e6 / reps)
    return float(np.median(samples)), len(samples)


def bench(args):
    rng = np.random.default_rng(1)
    obs, coord, action = args.obs_dim, args.coord_dim, args.action_dim
    hidden = [int(x) for x in args.actor_hidden.split(",")]
    state_h = [int(x) for x in args.critic_state_hidden.split(",")]
    action_h = [int(x) for x in args.critic_action_hidden.split(",")]
    trunk_h = [int(x) for x in args.critic_hidden.split(",")]

    def nets():
        a = Net(actor_specs(obs, coord, hidden, action))
        init_torch(a, a.names[-2], rng)
        c = Net(critic_specs(obs, action, state_h, action_h, trunk_h))
        init_torch(c, c.names[-2], rng)
        return a, c

    actor_net, _ = nets()
    actor = Actor(actor_net)
    o1 = rng.uniform(-1, 1, size=(1, obs)).astype(F32)
    c1 = rng.uniform(-1, 1, size=(1, coord)).astype(F32)
    forward_us, forward_samples = median_us(lambda: actor.forward(o1, c1), 64, args.seconds)

    learners, replays = [], []
    for _ in range(args.agents):
        a, c = nets()
        learners.append(Learner(a, c, DEFAULT_HP))
        replays.append(Replay(max(args.replay_rows, args.batch), obs, action, coord, rng))

    def round_():
        for learner, replay in zip(learners, replays):
            learner.update(replay.sample(args.batch))

    round_us, round_samples = median_us(round_, 1, args.seconds)
    return {
        "numpy_actor_forward_b1_us": forward_us,
        "numpy_actor_forward_samples": forward_samples,
        "numpy_ddpg_update_round_ms": round_us / 1e3,
        "numpy_ddpg_update_rounds": round_samples,
        "numpy_agents": args.agents,
        "numpy_batch": args.batch,
        "numpy_actor_input_dim": obs + coord,
        "numpy_version": np.__version__,
        "numpy_blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }


def parity(case):
    """Batch-1 forward and one update on the case's networks and minibatch (see lab's test)."""
    def net(tensors):
        n = Net([(t["name"], t["shape"]) for t in tensors])
        for t in tensors:
            n.tensors[t["name"]][...] = np.asarray(t["data"], dtype=F32).reshape(t["shape"])
        return n

    actor_net, critic_net = net(case["actor"]), net(case["critic"])
    arr = {k: np.asarray(v, dtype=F32) for k, v in case["batch"].items()}
    n = int(case["batch_size"])
    obs, coord, action = case["obs_dim"], case["coord_dim"], case["action_dim"]
    b = {"obs": arr["obs"].reshape(n, obs), "action": arr["action"].reshape(n, action),
         "coord": arr["coord"].reshape(n, coord), "reward": arr["reward"],
         "next_obs": arr["next_obs"].reshape(n, obs),
         "next_coord": arr["next_coord"].reshape(n, coord), "done": arr["done"]}
    actor = Actor(actor_net)
    b1 = actor.forward(np.asarray(case["obs1"], dtype=F32)[None, :],
                       np.asarray(case["coord1"], dtype=F32)[None, :])[0]
    learner = Learner(actor_net, critic_net, case["hyper"])
    loss, mean_q = learner.update(b)
    after = learner.actor.forward(b["obs"], b["coord"])
    return {
        "actor_b1": b1.astype(float).tolist(),
        "critic_loss": loss,
        "actor_q": mean_q,
        "actor_after": after.reshape(-1).astype(float).tolist(),
        "critic_after": learner.critic.forward(b["obs"], b["action"]).astype(float).tolist(),
        "actor_params": learner.actor.net.flat.astype(float).tolist(),
        "critic_params": learner.critic.net.flat.astype(float).tolist(),
        "target_actor_params": learner.target_actor.net.flat.astype(float).tolist(),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_network_args(ap, obs_dim=151)
    ap.add_argument("--parity", action="store_true", help="read a parity case on stdin")
    args = ap.parse_args()
    if args.parity:
        out = parity(json.load(sys.stdin))
    else:
        check_sizes(ap, args)
        out = bench(args)
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
