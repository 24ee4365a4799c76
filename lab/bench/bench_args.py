"""Command-line options shared by the policy baselines (`ddpg_numpy.py`, `torch_policy.py`):
the measured window and the network sizes, with the Rust bench's defaults."""


def add_network_args(ap, obs_dim):
    """The window and the sizes of the actor, the critic and the update round."""
    ap.add_argument("--seconds", type=float, default=1.0, help="measured wall time, s")
    ap.add_argument("--agents", type=int, default=6)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--obs-dim", type=int, default=obs_dim)
    ap.add_argument("--coord-dim", type=int, default=8)
    ap.add_argument("--action-dim", type=int, default=3)
    ap.add_argument("--actor-hidden", default="256,256,256")
    ap.add_argument("--critic-state-hidden", default="64")
    ap.add_argument("--critic-action-hidden", default="64")
    ap.add_argument("--critic-hidden", default="256")
    ap.add_argument("--replay-rows", type=int, default=4096)


def check_sizes(ap, args):
    """Every size at least 1 and a positive window, else a usage error."""
    if min(args.agents, args.batch, args.obs_dim, args.coord_dim, args.action_dim) < 1:
        ap.error("sizes must be at least 1")
    if args.seconds <= 0:
        ap.error("--seconds must be positive")
