#!/usr/bin/env python3
"""PyTorch reference of whole learner updates, for `ovi grads --learner` (not run in CI).

The losses of QMIX, QPLEX, CW-QMIX, QMIX-OVI and QPLEX-OVI are written here from the
equations (the OVI paper's Eq. 4-12, the WQMIX and pymarl semantics as
docs/reference/algorithms.md states them), on pymarl-style tensors [B, T+1, ...], and
differentiated by autograd term by term. The modules reused from torch_reference.py
(QMIX, QPLEX mixers, the GRU agent) are themselves checked against `ovi grads --module`;
the central Q*, OVI's MLP joint value and the instructors are defined below from the
reference text.

Subcommand:

  generate [--out tests/fixtures/learner_grads]
      For every case writes `<case>/config.toml` (an `ovi train` config: sizes and
      settings), `<case>/weights.safetensors` (online networks and `target.` copies under
      their checkpoint names; the targets are perturbed so that online != target),
      `<case>/batch.safetensors` (pymarl EpisodeBatch layout, docs/reference/interop.md
      §5), and the reference results `expected.safetensors` (float32) and
      `expected_f64.safetensors` (the same float32-valued inputs computed in float64):
      every loss term (0-d), `grad_norm`, the weight-one fraction, and
      `grad.<term>.<parameter>` for every term and online parameter.

      Every discrete decision of the update (greedy and suggested actions, the CW/OVI
      weight comparisons, the sign of each instructor TD error) is checked to be far
      from a tie (margin 1e-3); a draw that comes too close is redrawn with the next seed,
      so float32 rounding cannot flip a decision between two correct implementations.

Run with a Python that has torch and safetensors:
  ~/torch/bin/python scripts/torch_grads_reference.py generate
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import torch  # noqa: E402
import torch.nn as nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from safetensors.torch import save_file  # noqa: E402

from torch_reference import QMixer, QplexMixer, RNNAgent, stack  # noqa: E402

MARGIN = 1e-3

# Sizes of the fixtures: the matrix environment fixes n = 2, |A| = 3 and lets the config
# choose the observation and state widths; the batch is synthetic (the environment only
# fixes the sizes), B = 3 episodes over T = 3 steps: one terminal after 1 step, one
# terminal after 2, one cut by the time limit after 3 (it bootstraps from slot T).
N, A, OBS, S = 2, 3, 4, 6
B, T = 3, 3
LENGTHS = [1, 2, 3]
TERMINAL = [True, True, False]
H = 8           # learner.agent_hidden
EMBED = 4       # learner.mixing_embed
HYPER = 8       # learner.hypernet_embed
KERNELS, ADV_LAYERS, ADV_EMBED = 2, 2, 8
CENTRAL = 8     # learner.wqmix.central_embed
JOINT = 8       # learner.ovi.joint_embed
INSTR = 8       # learner.ovi.instructor_hidden
GAMMA, W_ALPHA, BETA, LAMBDA, KL_COEF = 0.9, 0.1, 0.1, 0.1, 0.7

CASES = [
    ("qmix", "qmix", "central_q"),
    ("qplex", "qplex", "central_q"),
    ("cw_qmix", "cw-qmix", "central_q"),
    ("qmix_ovi", "qmix-ovi", "central_q"),
    ("qplex_ovi", "qplex-ovi", "central_q"),
    ("qmix_ovi_mlp", "qmix-ovi", "mlp"),
    ("qplex_ovi_mlp", "qplex-ovi", "mlp"),
]


def config_toml(algo, joint):
    return f"""# Written by scripts/torch_grads_reference.py: the sizes and settings of the fixture.
seed = 0

[env]
kind = "matrix"
payoff = [[8, -12, -12], [-12, 6, 0], [-12, 0, 6]]
obs_dim = {OBS}
state_dim = {S}

[learner]
algo = "{algo}"
gamma = {GAMMA}
agent_hidden = {H}
mixing_embed = {EMBED}
hypernet_layers = 2
hypernet_embed = {HYPER}

[learner.qplex]
num_kernel = {KERNELS}
adv_hypernet_layers = {ADV_LAYERS}
adv_hypernet_embed = {ADV_EMBED}

[learner.wqmix]
w_alpha = {W_ALPHA}
central_embed = {CENTRAL}

[learner.ovi]
beta = {BETA}
lambda = {LAMBDA}
kl_coef = {KL_COEF}
joint = "{joint}"
joint_embed = {JOINT}
instructor_input = "state_obs_id"
instructor_hidden = {INSTR}
"""


# --------------------------------------------------------------------------- modules
class CentralQ(nn.Module):
    """WQMIX's unconstrained mixer: Q*(s, q^c) = FF([s, q^c]) + V*(s), FF with three ReLU
    hidden layers, V* with one."""

    def __init__(self):
        super().__init__()
        self.net = stack([S + N, CENTRAL, CENTRAL, CENTRAL, 1])
        self.V = stack([S, CENTRAL, 1])

    def forward(self, qs, states):
        return self.net(torch.cat([states, qs], dim=1)) + self.V(states)


class JointMlp(nn.Module):
    """OVI's literal Q_jt(s, a) = MLP([s, onehot(a_1), ..., onehot(a_n)]), 3 hidden."""

    def __init__(self):
        super().__init__()
        self.net = stack([S + N * A, JOINT, JOINT, JOINT, 1])

    def forward(self, states, onehot_joint):
        return self.net(torch.cat([states, onehot_joint], dim=1))


class Instructor(nn.Module):
    """Q_I^i(s, .) = MLP([s, o_i, onehot(i)]) with two ReLU hidden layers."""

    def __init__(self):
        super().__init__()
        self.net = stack([S + OBS + N, INSTR, INSTR, A])

    def forward(self, x):
        return self.net(x)


class Learner(nn.Module):
    """The networks of one learner under their checkpoint component names."""

    def __init__(self, algo, joint):
        super().__init__()
        self.agent = RNNAgent(OBS + A + N, H, A)
        if algo in ("qplex", "qplex-ovi"):
            self.mixer = QplexMixer(N, A, S, HYPER, KERNELS, ADV_LAYERS, ADV_EMBED)
        else:
            self.mixer = QMixer(N, S, EMBED, 2, HYPER)
        self.joint = None
        if algo == "cw-qmix" or (algo.endswith("-ovi") and joint == "central_q"):
            self.central_agent = RNNAgent(OBS + A + N, H, A)
            self.central_mixer = CentralQ()
        elif algo.endswith("-ovi"):
            self.joint = nn.Sequential(*JointMlp().net)
        if algo.endswith("-ovi"):
            self.instructor = nn.Sequential(*Instructor().net)


# --------------------------------------------------------------------------- the update
def masked_argmax(q, avail):
    return torch.where(avail, q, torch.full_like(q, -float("inf"))).argmax(dim=-1)


def masked_max(q, avail):
    return torch.where(avail, q, torch.full_like(q, -float("inf"))).max(dim=-1).values


def unroll(agent, batch):
    """Utilities [B, T+1, n, |A|] of the agents over the whole batch, h = 0 at t = 0,
    inputs [o_i, onehot(last action) (zeros at t = 0), onehot(i)]."""
    obs, actions = batch["obs"], batch["actions"][..., 0]
    dt = obs.dtype
    h = torch.zeros(B * N, H, dtype=dt)
    eye = torch.eye(N, dtype=dt).unsqueeze(0).expand(B, N, N)
    qs = []
    for t in range(T + 1):
        last = torch.zeros(B, N, A, dtype=dt)
        if t > 0:
            last = F.one_hot(actions[:, t - 1], A).to(dt)
        x = torch.cat([obs[:, t], last, eye], dim=-1).reshape(B * N, -1)
        h = agent.rnn(F.relu(agent.fc1(x)), h)
        qs.append(agent.fc2(h).reshape(B, N, A))
    return torch.stack(qs, dim=1)


def pick(q, a):
    """q [B, T', n, |A|] at actions a [B, T', n] -> [B, T', n]."""
    return q.gather(-1, a.unsqueeze(-1)).squeeze(-1)


def flat(x):
    return x.reshape(B * T, *x.shape[2:])


def onehot_joint(a, dt):
    return F.one_hot(a, A).to(dt).reshape(B * T, N * A)


def mixer_q(net, algo, chosen, states, actions, maxq, dt):
    if algo in ("qplex", "qplex-ovi"):
        return net.mixer(flat(chosen), flat(states), onehot_joint(actions, dt), flat(maxq))
    return net.mixer(flat(chosen), flat(states))


def central_q(net, q_central, states, actions):
    return net.central_mixer(flat(pick(q_central, actions)), flat(states))


def update(algo, joint, net, tgt, batch, decisions):
    """Every loss term of one update, from the equations; `decisions` collects the
    margins of every discrete choice."""
    dt = batch["obs"].dtype
    avail = batch["avail_actions"] > 0.5
    # A row with no available action (padding) reads as every action available.
    avail = avail | ~avail.any(dim=-1, keepdim=True)
    actions = batch["actions"][:, :T, :, 0]
    states = batch["state"]
    r = batch["reward"][:, :T, 0].reshape(B * T, 1)
    term = batch["terminated"][:, :T, 0].to(dt)
    mask = batch["filled"][:, :T, 0].to(dt).clone()
    mask[:, 1:] = mask[:, 1:] * (1 - term[:, :-1])
    mask = mask.reshape(B * T, 1)
    term = term.reshape(B * T, 1)
    msum = mask.sum()

    q = unroll(net.agent, batch)
    with torch.no_grad():
        tq = unroll(tgt.agent, batch)
    qd = q.detach()
    greedy_next = masked_argmax(qd[:, 1:], avail[:, 1:])
    greedy_now = masked_argmax(qd[:, :T], avail[:, :T])
    for k, qq, av in ((1, qd[:, 1:], avail[:, 1:]), (0, qd[:, :T], avail[:, :T])):
        top2 = torch.where(av, qq, torch.full_like(qq, -1e30)).topk(2, dim=-1).values
        decisions.append(("greedy", (top2[..., 0] - top2[..., 1]).min().item()))
    chosen = pick(q[:, :T], actions)
    maxq = masked_max(qd[:, :T], avail[:, :T])
    terms = {}

    uses_central = algo == "cw-qmix" or (algo.endswith("-ovi") and joint == "central_q")
    if uses_central:
        qc = unroll(net.central_agent, batch)
        with torch.no_grad():
            tqc = unroll(tgt.central_agent, batch)

    def joint_target(s, acts, step):
        """Q_jt^-(s, acts) (or Q*^-) at time slots step..step+T, values."""
        with torch.no_grad():
            if uses_central:
                return tgt.central_mixer(flat(pick(tqc[:, step:step + T], acts)),
                                         flat(s))
            return tgt.joint(torch.cat([flat(s), onehot_joint(acts, dt)], dim=1))

    # y (double Q): the target head, or the target joint value, at the online greedy a'.
    with torch.no_grad():
        if algo in ("qmix", "qplex"):
            tmax = masked_max(tq[:, 1:], avail[:, 1:])
            nxt = mixer_q(tgt, algo, pick(tq[:, 1:], greedy_next), states[:, 1:],
                          greedy_next, tmax, dt)
        else:
            nxt = joint_target(states[:, 1:], greedy_next, 1)
        y = r + GAMMA * (1 - term) * nxt

    q_tot = mixer_q(net, algo, chosen, states[:, :T], actions, maxq, dt)
    td2 = (q_tot - y) ** 2

    def mmean(x):
        return (x * mask).sum() / msum

    if algo in ("qmix", "qplex"):
        terms["loss_td"] = mmean(td2)
        terms["loss"] = terms["loss_td"]
        return terms, {}

    # Q*(s, a) / Q_jt(s, a), online, regressed on y.
    if uses_central:
        q_j = central_q(net, qc[:, :T], states[:, :T], actions)
    else:
        q_j = net.joint(torch.cat([flat(states[:, :T]), onehot_joint(actions, dt)], dim=1))
    l_joint = mmean((q_j - y) ** 2)

    def weight(reference, low):
        q_ref = joint_target(states[:, :T], reference, 0)
        same = (actions == reference).all(dim=-1).reshape(B * T, 1)
        decisions.append(("weight", (y - q_ref).abs().min().item()))
        w = torch.where(same | (y > q_ref), torch.ones_like(y), torch.full_like(y, low))
        frac = ((w == 1).to(dt) * mask).sum() / msum
        return w, frac

    if algo == "cw-qmix":
        w, frac = weight(greedy_now, W_ALPHA)
        terms["loss_qmix"] = mmean(w * td2)
        terms["loss_central"] = l_joint
        terms["loss"] = terms["loss_qmix"] + terms["loss_central"]
        return terms, {"w_one_frac": frac}

    # The instructors Q_I^i(s_t, .) from [s_t, o_t^i, onehot(i)].
    eye = torch.eye(N, dtype=dt).reshape(1, 1, N, N).expand(B, T, N, N)
    s_rep = states[:, :T].unsqueeze(2).expand(B, T, N, S)
    x_i = torch.cat([s_rep, batch["obs"][:, :T], eye], dim=-1)
    q_i = net.instructor(x_i)                                  # [B, T, n, |A|]
    delta = y.reshape(B, T, 1) - pick(q_i, actions)            # [B, T, n]
    decisions.append(("delta", delta.detach().abs().min().item()))
    w_i = torch.where(delta.detach() >= 0, torch.ones_like(delta),
                      torch.full_like(delta, BETA))
    l_opt = ((w_i * delta ** 2).sum(-1).reshape(B * T, 1) * mask).sum() / msum
    suggested = masked_argmax(q_i.detach(), avail[:, :T])
    top2 = torch.where(avail[:, :T], q_i.detach(), torch.full_like(q_i, -1e30)).topk(2, -1)
    decisions.append(("suggested", (top2.values[..., 0] - top2.values[..., 1]).min().item()))

    if algo == "qmix-ovi":
        omega, frac = weight(suggested, LAMBDA)
        terms["loss_td_jt"] = l_joint
        terms["loss_g"] = mmean(omega * td2)
        terms["loss_opt"] = l_opt
        terms["loss"] = terms["loss_td_jt"] + terms["loss_g"] + terms["loss_opt"]
        return terms, {"omega_one_frac": frac}

    # QPLEX-OVI: KL(pi_i || pi_I^i) over the available actions, pi_I held constant.
    av = avail[:, :T]

    def log_softmax_available(x):
        """log softmax over the available entries (finite everywhere; the unavailable
        entries are discarded below), so that no -inf enters the backward."""
        m = masked_max(x.detach(), av).unsqueeze(-1)
        z = torch.where(av, (x - m).exp(), torch.zeros_like(x)).sum(-1, keepdim=True)
        return x - (z.log() + m)

    log_pi = log_softmax_available(q[:, :T])
    log_pi_i = log_softmax_available(q_i.detach())
    kl_terms = torch.where(av, log_pi.exp() * (log_pi - log_pi_i), torch.zeros_like(q_i))
    kl = kl_terms.sum(-1).sum(-1).reshape(B * T, 1)
    terms["loss_td"] = mmean(td2)
    terms["loss_td_jt"] = l_joint
    terms["loss_l"] = mmean(kl)
    terms["loss_opt"] = l_opt
    terms["loss"] = (terms["loss_td"] + terms["loss_td_jt"] + KL_COEF * terms["loss_l"]
                     + terms["loss_opt"])
    return terms, {}


# --------------------------------------------------------------------------- data
def make_batch(gen):
    """A synthetic batch in pymarl's EpisodeBatch layout (float32 / int64 / uint8)."""
    obs = torch.zeros(B, T + 1, N, OBS)
    state = torch.zeros(B, T + 1, S)
    avail = torch.zeros(B, T + 1, N, A, dtype=torch.uint8)
    actions = torch.zeros(B, T + 1, N, 1, dtype=torch.int64)
    reward = torch.zeros(B, T + 1, 1)
    terminated = torch.zeros(B, T + 1, 1, dtype=torch.uint8)
    filled = torch.zeros(B, T + 1, 1, dtype=torch.uint8)
    for e, (length, terminal) in enumerate(zip(LENGTHS, TERMINAL)):
        for t in range(length + 1):  # slot `length` holds the last observation
            obs[e, t] = torch.randn(N, OBS, generator=gen)
            state[e, t] = torch.randn(S, generator=gen)
            a = (torch.rand(N, A, generator=gen) < 0.7).to(torch.uint8)
            a[:, 0] |= (a.sum(-1) == 0).to(torch.uint8)  # at least one available
            avail[e, t] = a
            filled[e, t] = 1
            if t < length:
                for i in range(N):
                    choices = a[i].nonzero().flatten()
                    k = torch.randint(len(choices), (1,), generator=gen).item()
                    actions[e, t, i, 0] = choices[k]
                reward[e, t, 0] = torch.randn(1, generator=gen).item() * 2
        if terminal:
            terminated[e, length - 1, 0] = 1
    return dict(obs=obs, state=state, avail_actions=avail, actions=actions, reward=reward,
                terminated=terminated, filled=filled)


def results(algo, joint, net, tgt, batch, dt):
    net = net.to(dt)
    tgt = tgt.to(dt)
    b = {k: (v.to(dt) if v.is_floating_point() else v) for k, v in batch.items()}
    decisions = []
    terms, diags = update(algo, joint, net, tgt, b, decisions)
    params = list(net.named_parameters())
    out = {}
    for name, v in terms.items():
        out[name] = v.detach().clone()
    for name, v in diags.items():
        out[f"diagnostic.{name}"] = v.detach().clone()
    grads = {}
    for tname, v in terms.items():
        gs = torch.autograd.grad(v, [p for _, p in params], retain_graph=True,
                                 allow_unused=True)
        for (pname, p), g in zip(params, gs):
            g = torch.zeros_like(p) if g is None else g
            out[f"grad.{tname}.{pname}"] = g.detach().clone()
        grads[tname] = gs
    total = torch.sqrt(sum((g ** 2).sum() for g in grads["loss"] if g is not None))
    out["grad_norm"] = total.detach().clone()
    for k, v in out.items():
        if not torch.isfinite(v).all():
            raise SystemExit(f"{algo}: `{k}` is not finite in the reference")
    return {k: v.contiguous() for k, v in out.items()}, decisions


def generate(out_dir):
    rows = []
    for case, algo, joint in CASES:
        seed = 0
        while True:
            gen = torch.Generator().manual_seed(1000 + seed)
            torch.manual_seed(2000 + seed)
            net = Learner(algo, joint)
            tgt = Learner(algo, joint)
            with torch.no_grad():
                for (_, p), (_, q) in zip(net.named_parameters(), tgt.named_parameters()):
                    q.copy_(p + 0.1 * torch.randn(p.shape, generator=gen))
            batch = make_batch(gen)
            exp32, dec32 = results(algo, joint, net, tgt, batch, torch.float32)
            exp64, dec64 = results(algo, joint, net.double(), tgt.double(), batch,
                                   torch.float64)
            net, tgt = net.float(), tgt.float()
            if min(m for _, m in dec64) > MARGIN:
                break
            seed += 1
        d = os.path.join(out_dir, case)
        os.makedirs(d, exist_ok=True)
        with open(os.path.join(d, "config.toml"), "w") as f:
            f.write(config_toml(algo, joint))
        weights = {k: v.float().contiguous() for k, v in net.state_dict().items()}
        weights.update({f"target.{k}": v.float().contiguous()
                        for k, v in tgt.state_dict().items()})
        meta = {"format": "pt", "producer": "scripts/torch_grads_reference.py",
                "learner": algo, "seed": str(seed)}
        save_file(weights, os.path.join(d, "weights.safetensors"), metadata=meta)
        save_file({k: v.contiguous() for k, v in batch.items()},
                  os.path.join(d, "batch.safetensors"), metadata=meta)
        save_file(exp32, os.path.join(d, "expected.safetensors"),
                  metadata={**meta, "dtype": "float32"})
        save_file(exp64, os.path.join(d, "expected_f64.safetensors"),
                  metadata={**meta, "dtype": "float64"})
        terms = [k for k in exp32 if not k.startswith("grad") and "." not in k]
        rows.append((case, algo, joint, seed, len(weights), terms,
                     min(m for _, m in dec64)))
        print(f"{case}: {algo} ({joint}), seed {seed}, terms {terms}")
    write_readme(out_dir, rows)


def write_readme(out_dir, rows):
    lines = [
        "# PyTorch reference fixtures for `ovi grads --learner`",
        "",
        "Generated by `scripts/torch_grads_reference.py generate` (do not edit by hand)",
        f"with torch {torch.__version__} (CPU). The losses there are written from the",
        "equations (docs/reference/algorithms.md), not from `ovi`'s code.",
        "",
        "Each case: `config.toml`, `weights.safetensors` (online and `target.` networks),",
        "`batch.safetensors` (pymarl EpisodeBatch layout, B = 3, T = 3: terminal after 1",
        "and 2 steps, one cut by the time limit after 3), `expected.safetensors`",
        "(float32) and `expected_f64.safetensors` (float64 on the same float32 values).",
        "",
        "| case | learner | joint | redraws | weight tensors | terms | smallest decision margin |",
        "|---|---|---|---|---|---|---|",
    ]
    for case, algo, joint, seed, nw, terms, margin in rows:
        lines.append(f"| `{case}` | {algo} | {joint} | {seed} | {nw} | "
                     f"{', '.join(terms)} | {margin:.2e} |")
    with open(os.path.join(out_dir, "README.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate")
    g.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "tests",
                                                 "fixtures", "learner_grads"))
    args = ap.parse_args()
    if args.cmd == "generate":
        generate(os.path.normpath(args.out))


if __name__ == "__main__":
    main()
