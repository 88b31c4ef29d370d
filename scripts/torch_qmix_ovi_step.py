#!/usr/bin/env python3
"""PyTorch CPU timing of one QMIX-OVI learner update at the predator-prey shape.

This script exists to give the Criterion bench `learner/qmix_ovi_step/predprey`
(benches/learner.rs: one `Driver::<Ovi>::train` call with the `pred-prey/qmix-ovi`
preset) a PyTorch ratio. It times, in float32 on the CPU, for every N in --threads
(torch.set_num_threads(N)), one complete update of the same computation:

  1. agent inputs [o_t^i, onehot(a_{t-1}^i) (zeros at t = 0), onehot(i)] (75+6+8 = 89)
     for t = 0..T, built once per update and shared by the three unrolls below;
  2. three pymarl RNNAgent unrolls (fc1 89->64, ReLU, GRUCell 64x64, fc2 64->6) over the
     T+1 = 201 steps, B*n = 256 rows a step, h0 = 0: the online agent and the online
     central agent (WQMIX's Q*, its own weights) with autograd, the target central agent
     under torch.no_grad();
  3. no grad: the online greedy next actions (double Q, unavailable actions masked),
     y = r + gamma (1 - term) Q*_target(s_{t+1}, tqc_{t+1} at a'_{t+1});
  4. L_TD^jt = sum m (Q*(s_t, qc_t at a_t) - y)^2 / sum m  (QMixerCentralFF:
     FF([s, q]) 308-256-256-256-1 + V(s) 300-256-1, on T*B = 6400 samples);
  5. instructors Q_I(s_t, o_t^i, i): MLP 383-64-64-6 on T*B*n = 51200 agent-steps,
     delta_i = y - Q_I^i(a_t^i), L_opt = sum m sum_i w_i delta_i^2 / sum m,
     w_i = 1 if delta_i >= 0 else beta = 0.1;
  6. no grad: suggested actions = argmax Q_I (available actions), the target Q* at them,
     omega = 1 where a_t equals the suggestion for every agent or y > Q*_target(s_t, a^),
     else lambda = 0.1;
  7. L_g = sum m omega (Q_tot(s_t, q_t at a_t) - y)^2 / sum m with the pymarl QMixer
     (embed 32, hypernet_embed 64, hypernet_layers 2);
  8. total = L_TD^jt + L_g + L_opt; zero_grad; one backward; global grad-norm clip at 10
     over every online parameter (agent, central agent, QMIX mixer, central mixer,
     instructor); RMSprop(lr 5e-4, alpha 0.99, eps 1e-5) step. The loss terms, the pre-clip
     grad norm, the fraction of omega = 1 and the instructors' agreement with the greedy
     actions are read back every update, as the Rust learner's TrainReport does (cheap).

Batch (synthetic, like the Rust bench's shape; the Rust bench uses a batch collected from
the environment with uniform exploration): B = 32 episodes, T = 200 steps, n = 8 agents,
|A| = 6, obs_dim 75, state_dim 300. Observations and states are 0/1 with P(1) = 0.05
(PyTorch's dense kernels do not exploit sparsity; the Rust bench reports its density on
stderr). All actions available, random actions and rewards, terminated = 0, mask = 1.

Semantics follow docs/reference/algorithms.md (sections 1, 2 and 4, QMIX-OVI) and the
Rust learner crates/algo/src/learner/ovi.rs. Notes and deviations:
  - L_opt is normalised by sum m over *time steps* (T*B samples), with the per-agent
    terms summed, as the spec (Sigma mask * Sigma_i w_i delta_i^2 / Sigma mask) and the
    Rust learner (`masked_mean(.., u.mask_sum)`) do (not over agent-steps, which would be
    a factor n smaller). It changes no timing.
  - The agents are unrolled with a plain pymarl-style Python loop, one fc1 + GRUCell +
    fc2 per step. Computing fc1 and the GRU's input product for all 201 steps in one GEMM
    would be faster; pymarl does not do it, so neither does this script.
  - The instructor's first layer is by default a plain Linear(383 -> 64) over the
    concatenated [s, o_i, onehot(i)] rows (what a PyTorch user writes). The Rust
    Instructor::forward_factored splits it as s W_s^T (6400 rows) + [o_i, i] W_r^T
    (51200 rows), n times less work on the state part; `--instructor factored` times the
    same algebraic split in PyTorch (identical values).
  - The Rust Driver also checks the loss and the norm for finiteness and would copy the
    targets every 200 episodes (never in the bench, episode = 0); nothing of that here
    beyond reading the scalars back.
  - The two target Q* evaluations (at a'_{t+1} on s_{t+1}, at a^_t on s_t) are two
    separate 6400-row forwards, as in the Rust learner.

Timing: the method of the PyTorch baseline described in docs/reference/torch-baseline.md. Warm-up, then samples for
about --min-time seconds (at least 21 samples, 3 with --quick), each timed with
time.perf_counter; the median per update is reported with p10/p90. By default the script
re-executes itself with glibc malloc tuned to keep freed memory
(MALLOC_MMAP_THRESHOLD_=32 MiB, MALLOC_TRIM_THRESHOLD_=16 GiB), as the baseline does;
`--malloc default` measures plain glibc.

GFLOP/s counts only matmul/bmm multiply-adds (2 flops each), forward and backward, per
layer exactly as torch_baseline.py counts them (weight grads always, input grads only
where the input requires grad; all T+1 agent steps are back-propagated by autograd).
Elementwise work, gathers, argmaxes and the optimiser are not counted, so the figure is
"useful matmul work per second", not hardware utilisation.

Usage:
  ~/torch/bin/python torch_qmix_ovi_step.py [--threads 1[,2]] [--min-time 1.0] [--quick]
      [--malloc tuned|default] [--instructor plain[,factored]] [--json PATH]
"""

MALLOC_TUNED_ENV = {"MALLOC_MMAP_THRESHOLD_": "33554432", "MALLOC_TRIM_THRESHOLD_": "17179869184"}


def _maybe_reexec_with_tuned_malloc():
    import os as _os
    import sys as _sys
    argv = _sys.argv[1:]
    mode = "tuned"
    for i, a in enumerate(argv):
        if a == "--malloc" and i + 1 < len(argv):
            mode = argv[i + 1]
        elif a.startswith("--malloc="):
            mode = a.split("=", 1)[1]
    if mode == "tuned" and any(_os.environ.get(k) != v for k, v in MALLOC_TUNED_ENV.items()):
        env = dict(_os.environ, **MALLOC_TUNED_ENV)
        _os.execve(_sys.executable, [_sys.executable, _os.path.abspath(__file__)] + argv, env)


if __name__ == "__main__":
    _maybe_reexec_with_tuned_malloc()

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

warnings.filterwarnings("ignore", message=".*Failed to initialize NumPy.*")

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn as nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402

DTYPE = torch.float32

# predator-prey preset shapes and the pred-prey/qmix-ovi learner settings
B, T, N_AGENTS, N_ACTIONS, OBS_DIM, STATE_DIM = 32, 200, 8, 6, 75, 300
AGENT_HIDDEN = 64
MIX_EMBED, HYPER_EMBED = 32, 64
CENTRAL_EMBED = 256
INSTR_HIDDEN = 64
GAMMA, BETA, LAMBDA = 0.99, 0.1, 0.1
LR, RMS_ALPHA, RMS_EPS, GRAD_CLIP = 5e-4, 0.99, 1e-5, 10.0
DENSITY = 0.05
MASKED_Q = -9999999.0  # pymarl's value for unavailable actions before max/argmax


# --------------------------------------------------------------------------
# timing (same method as torch_baseline.py)
# --------------------------------------------------------------------------
def time_fn(fn, min_time, warmup=3, min_samples=21, max_samples=3000):
    """Median seconds per call of fn(). Warm-up, then samples for ~min_time s."""
    for _ in range(warmup):
        fn()
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    inner = max(1, int(1e-3 / one + 0.999))  # batch calls shorter than 1 ms (never here)
    samples = []
    start = time.perf_counter()
    while len(samples) < min_samples or (
        time.perf_counter() - start < min_time and len(samples) < max_samples
    ):
        t = time.perf_counter()
        for _ in range(inner):
            fn()
        samples.append((time.perf_counter() - t) / inner)
    samples.sort()
    n = len(samples)
    return {
        "median_s": statistics.median(samples),
        "p10_s": samples[n // 10],
        "p90_s": samples[(9 * n) // 10],
        "samples": n,
        "calls_per_sample": inner,
    }


# --------------------------------------------------------------------------
# networks (pymarl layouts and names)
# --------------------------------------------------------------------------
class RNNAgent(nn.Module):
    """pymarl's RNNAgent: fc1 -> ReLU -> GRUCell -> fc2."""

    def __init__(self, input_shape, hidden, n_actions):
        super().__init__()
        self.hidden = hidden
        self.fc1 = nn.Linear(input_shape, hidden)
        self.rnn = nn.GRUCell(hidden, hidden)
        self.fc2 = nn.Linear(hidden, n_actions)

    def forward(self, inputs, hidden_state):
        x = F.relu(self.fc1(inputs))
        h = self.rnn(x, hidden_state.reshape(-1, self.hidden))
        return self.fc2(h), h


class QMixer(nn.Module):
    """pymarl's QMixer with hypernet_layers = 2."""

    def __init__(self, n_agents, state_dim, embed_dim=MIX_EMBED, hypernet_embed=HYPER_EMBED):
        super().__init__()
        self.n_agents, self.state_dim, self.embed_dim = n_agents, state_dim, embed_dim
        self.hyper_w_1 = nn.Sequential(
            nn.Linear(state_dim, hypernet_embed), nn.ReLU(),
            nn.Linear(hypernet_embed, embed_dim * n_agents))
        self.hyper_w_final = nn.Sequential(
            nn.Linear(state_dim, hypernet_embed), nn.ReLU(),
            nn.Linear(hypernet_embed, embed_dim))
        self.hyper_b_1 = nn.Linear(state_dim, embed_dim)
        self.V = nn.Sequential(nn.Linear(state_dim, embed_dim), nn.ReLU(), nn.Linear(embed_dim, 1))

    def forward(self, agent_qs, states):  # agent_qs [rows, n], states [rows, S] -> [rows, 1]
        qs = agent_qs.reshape(-1, 1, self.n_agents)
        w1 = torch.abs(self.hyper_w_1(states)).view(-1, self.n_agents, self.embed_dim)
        b1 = self.hyper_b_1(states).view(-1, 1, self.embed_dim)
        hidden = F.elu(torch.bmm(qs, w1) + b1)
        w_final = torch.abs(self.hyper_w_final(states)).view(-1, self.embed_dim, 1)
        v = self.V(states).view(-1, 1, 1)
        return (torch.bmm(hidden, w_final) + v).view(-1, 1)


class QMixerCentralFF(nn.Module):
    """WQMIX's unconstrained central mixer: Q* = net([s, q]) + V(s)."""

    def __init__(self, n_agents, state_dim, embed=CENTRAL_EMBED):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(state_dim + n_agents, embed), nn.ReLU(),
            nn.Linear(embed, embed), nn.ReLU(),
            nn.Linear(embed, embed), nn.ReLU(),
            nn.Linear(embed, 1))
        self.V = nn.Sequential(nn.Linear(state_dim, embed), nn.ReLU(), nn.Linear(embed, 1))

    def forward(self, agent_qs, states):  # [rows, n], [rows, S] -> [rows, 1]
        return self.net(torch.cat([states, agent_qs], dim=1)) + self.V(states)


class Instructor(nn.Module):
    """Q_I(s, o_i, i): MLP [s, o_i, onehot(i)] -> 64 -> 64 -> |A|, shared by all agents."""

    def __init__(self, in_dim, hidden, n_actions):
        super().__init__()
        self.fc1 = nn.Linear(in_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.fc3 = nn.Linear(hidden, n_actions)

    def head(self, h1_pre):
        return self.fc3(F.relu(self.fc2(F.relu(h1_pre))))

    def forward(self, x):  # [rows, in] -> [rows, |A|]
        return self.head(self.fc1(x))

    def forward_factored(self, states, rest, n_agents):
        """Same values; s W_s^T once per sample, broadcast to the sample's n agents."""
        s = states.shape[1]
        h_s = F.linear(states, self.fc1.weight[:, :s])                       # [rows, H]
        h_r = F.linear(rest, self.fc1.weight[:, s:], self.fc1.bias)          # [rows*n, H]
        h = (h_r.view(-1, n_agents, h_r.shape[1]) + h_s.unsqueeze(1)).reshape(h_r.shape)
        return self.head(h)


# --------------------------------------------------------------------------
# matmul flop counts (2 per multiply-add), as in torch_baseline.py
# --------------------------------------------------------------------------
def lin_flops(rows, layers):
    """(fwd, bwd) for Linear layers given as (in, out, input_requires_grad)."""
    fwd = sum(2 * rows * i * o for i, o, _ in layers)
    bwd = sum(2 * rows * i * o * (2 if g else 1) for i, o, g in layers)
    return fwd, bwd


def rnn_flops(rows, inp, h, na, steps):
    fwd = 2 * rows * (inp * h + 3 * h * h + 3 * h * h + h * na) * steps
    bwd = 2 * rows * (inp * h + 2 * 3 * h * h + 2 * 3 * h * h + 2 * h * na) * steps
    return fwd, bwd


def qmix_flops(rows, n, sd, e=MIX_EMBED, h=HYPER_EMBED):
    fwd, bwd = lin_flops(rows, [(sd, h, False), (h, e * n, True), (sd, h, False), (h, e, True),
                                (sd, e, False), (sd, e, False), (e, 1, True)])
    fwd += 2 * rows * n * e + 2 * rows * e
    bwd += 2 * rows * n * e * 2 + 2 * (2 * rows * e)  # agent qs require grad
    return fwd, bwd


def central_flops(rows, n, sd, e=CENTRAL_EMBED):
    # the first layer's input [s, q] requires grad (q does), so its input grad is computed
    return lin_flops(rows, [(sd + n, e, True), (e, e, True), (e, e, True), (e, 1, True),
                            (sd, e, False), (e, 1, True)])


def instructor_flops(samples, n, sd, od, na, hid, factored):
    rows = samples * n
    rest = [(hid, hid, True), (hid, na, True)]
    if factored:
        f1, b1 = lin_flops(samples, [(sd, hid, False)])
        f2, b2 = lin_flops(rows, [(od + n, hid, False)] + rest)
        return f1 + f2, b1 + b2
    return lin_flops(rows, [(sd + od + n, hid, False)] + rest)


def update_flops(factored):
    rows, steps, samples = B * N_AGENTS, T + 1, T * B
    inp = OBS_DIM + N_ACTIONS + N_AGENTS
    a_f, a_b = rnn_flops(rows, inp, AGENT_HIDDEN, N_ACTIONS, steps)
    c_f, c_b = central_flops(samples, N_AGENTS, STATE_DIM)
    m_f, m_b = qmix_flops(samples, N_AGENTS, STATE_DIM)
    i_f, i_b = instructor_flops(samples, N_AGENTS, STATE_DIM, OBS_DIM, N_ACTIONS, INSTR_HIDDEN,
                                factored)
    parts = {
        "agent_fwd_bwd": a_f + a_b,
        "central_agent_fwd_bwd": a_f + a_b,
        "target_central_agent_fwd": a_f,
        "central_mixer_fwd_bwd": c_f + c_b,
        "target_central_mixer_fwd_x2": 2 * c_f,
        "qmix_mixer_fwd_bwd": m_f + m_b,
        "instructor_fwd_bwd": i_f + i_b,
    }
    return sum(parts.values()), parts


# --------------------------------------------------------------------------
# the batch and the learner
# --------------------------------------------------------------------------
def make_batch(seed=0):
    """Time-major tensors (rows (t*B + b)*n + i, like the Rust batch)."""
    g = np.random.default_rng(seed)
    f32 = np.float32
    obs = (g.random((T + 1, B, N_AGENTS, OBS_DIM)) < DENSITY).astype(f32)
    state = (g.random((T + 1, B, STATE_DIM)) < DENSITY).astype(f32)
    actions = g.integers(0, N_ACTIONS, size=(T, B, N_AGENTS))
    return {
        "obs": torch.from_numpy(obs),
        "state": torch.from_numpy(state),
        "actions": torch.from_numpy(actions).long().unsqueeze(3),            # [T,B,n,1]
        # pymarl keeps the one-hot actions in the episode batch
        "actions_onehot": F.one_hot(torch.from_numpy(actions).long(), N_ACTIONS).to(DTYPE),
        "avail": torch.ones(T + 1, B, N_AGENTS, N_ACTIONS, dtype=DTYPE),
        "reward": torch.from_numpy(g.uniform(-1.0, 1.0, size=(T * B, 1)).astype(f32)),
        "terminated": torch.zeros(T * B, 1, dtype=DTYPE),
        "mask": torch.ones(T * B, 1, dtype=DTYPE),
    }


class QmixOviLearner:
    def __init__(self, seed=0, instructor_mode="plain"):
        torch.manual_seed(seed)
        inp = OBS_DIM + N_ACTIONS + N_AGENTS
        self.agent = RNNAgent(inp, AGENT_HIDDEN, N_ACTIONS).to(DTYPE)
        self.central_agent = RNNAgent(inp, AGENT_HIDDEN, N_ACTIONS).to(DTYPE)
        self.mixer = QMixer(N_AGENTS, STATE_DIM).to(DTYPE)
        self.central_mixer = QMixerCentralFF(N_AGENTS, STATE_DIM).to(DTYPE)
        self.instructor = Instructor(STATE_DIM + OBS_DIM + N_AGENTS, INSTR_HIDDEN,
                                     N_ACTIONS).to(DTYPE)
        # target copies (hard copies of the online networks; only the central ones are read)
        self.target_central_agent = copy.deepcopy(self.central_agent)
        self.target_central_mixer = copy.deepcopy(self.central_mixer)
        self.target_instructor = copy.deepcopy(self.instructor)  # kept, never read by the loss
        for m in (self.target_central_agent, self.target_central_mixer, self.target_instructor):
            for p in m.parameters():
                p.requires_grad_(False)
        self.params = [p for m in (self.agent, self.central_agent, self.mixer,
                                   self.central_mixer, self.instructor) for p in m.parameters()]
        self.opt = torch.optim.RMSprop(self.params, lr=LR, alpha=RMS_ALPHA, eps=RMS_EPS)
        self.factored = instructor_mode == "factored"

    @staticmethod
    def unroll(agent, inputs):
        """pymarl-style per-step loop; inputs [T+1, B*n, in] -> [T+1, B, n, |A|]."""
        h = torch.zeros(inputs.shape[1], agent.hidden, dtype=DTYPE)
        outs = []
        for t in range(inputs.shape[0]):
            q, h = agent(inputs[t], h)
            outs.append(q.view(B, N_AGENTS, N_ACTIONS))
        return torch.stack(outs, dim=0)

    def update(self, batch):
        obs, state, actions = batch["obs"], batch["state"], batch["actions"]
        avail, mask = batch["avail"], batch["mask"]
        mask_sum = mask.sum().clamp(min=1.0)
        n, na = N_AGENTS, N_ACTIONS
        ids = torch.eye(n, dtype=DTYPE)

        # 1. agent inputs for t = 0..T, shared by the three unrolls
        last = torch.cat([torch.zeros(1, B, n, na, dtype=DTYPE), batch["actions_onehot"]], dim=0)
        inputs = torch.cat([obs, last, ids.expand(T + 1, B, n, n)], dim=3).reshape(T + 1, B * n, -1)
        s_now = state[:T].reshape(T * B, STATE_DIM)
        s_next = state[1:].reshape(T * B, STATE_DIM)

        # 2. unrolls
        q = self.unroll(self.agent, inputs)             # [T+1, B, n, |A|]
        qc = self.unroll(self.central_agent, inputs)
        with torch.no_grad():
            tqc = self.unroll(self.target_central_agent, inputs)

            # 3. double-Q target from the target Q*
            q_masked = q.detach().masked_fill(avail == 0, MASKED_Q)
            greedy = q_masked.argmax(dim=3, keepdim=True)                    # [T+1, B, n, 1]
            tqc_next = torch.gather(tqc[1:], 3, greedy[1:]).reshape(T * B, n)
            next_v = self.target_central_mixer(tqc_next, s_next)
            y = batch["reward"] + GAMMA * (1.0 - batch["terminated"]) * next_v   # [T*B, 1]

        # 4. L_TD^jt
        qc_taken = torch.gather(qc[:T], 3, actions).reshape(T * B, n)
        q_jt = self.central_mixer(qc_taken, s_now)
        l_td_jt = (((q_jt - y) ** 2) * mask).sum() / mask_sum

        # 5. instructors and L_opt, one row per agent-step
        rest = torch.cat([obs[:T], ids.expand(T, B, n, n)], dim=3).reshape(T * B * n, -1)
        if self.factored:
            q_i = self.instructor.forward_factored(s_now, rest, n)
        else:
            s_rep = s_now.unsqueeze(1).expand(T * B, n, STATE_DIM).reshape(T * B * n, STATE_DIM)
            q_i = self.instructor(torch.cat([s_rep, rest], dim=1))            # [T*B*n, |A|]
        q_i_taken = torch.gather(q_i, 1, actions.reshape(T * B * n, 1))
        y_rep = y.repeat_interleave(n, dim=0)
        mask_rep = mask.repeat_interleave(n, dim=0)
        delta = y_rep - q_i_taken
        w_i = torch.where(delta.detach() >= 0, 1.0, BETA)
        l_opt = (w_i * delta ** 2 * mask_rep).sum() / mask_sum

        # 6. suggested actions and omega (no grad)
        with torch.no_grad():
            avail_now = avail[:T].reshape(T * B * n, na)
            suggested = q_i.detach().masked_fill(avail_now == 0, MASKED_Q).argmax(dim=1)
            suggested = suggested.view(T, B, n, 1)
            q_ref = self.target_central_mixer(
                torch.gather(tqc[:T], 3, suggested).reshape(T * B, n), s_now)
            same = (actions == suggested).all(dim=2).reshape(T * B, 1)
            omega = torch.where(same | (y > q_ref), 1.0, LAMBDA)

        # 7. L_g with the QMIX mixer on the taken actions
        q_taken = torch.gather(q[:T], 3, actions).reshape(T * B, n)
        q_tot = self.mixer(q_taken, s_now)
        l_g = (omega * (q_tot - y) ** 2 * mask).sum() / mask_sum

        # 8. one backward, clip, RMSprop
        loss = l_td_jt + l_g + l_opt
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, GRAD_CLIP)
        self.opt.step()

        # the report the Rust learner returns (scalars read back)
        with torch.no_grad():
            agree = (suggested == greedy[:T]).to(DTYPE).mean()
            omega_one = (omega == 1.0).to(DTYPE).mean()
        return {
            "loss": loss.item(), "loss_td_jt": l_td_jt.item(), "loss_g": l_g.item(),
            "loss_opt": l_opt.item(), "grad_norm": grad_norm.item(),
            "omega_one_frac": omega_one.item(), "instructor_agreement": agree.item(),
            "q_tot_mean": q_tot.detach().mean().item(), "target_mean": y.mean().item(),
        }


# --------------------------------------------------------------------------
def add(results, config, mode, threads, r, flops, extra=None):
    ms = r["median_s"] * 1e3
    row = {
        "section": "qmix_ovi_step", "config": config, "mode": mode, "threads": threads,
        "median_s": r["median_s"], "median_ms": ms, "p10_ms": r["p10_s"] * 1e3,
        "p90_ms": r["p90_s"] * 1e3, "samples": r["samples"],
        "calls_per_sample": r["calls_per_sample"],
        "flops": flops, "gflops": flops / r["median_s"] / 1e9 if flops else None,
    }
    if extra:
        row.update(extra)
    results.append(row)
    print(f"{row['section']:<13} {config:<10} {mode:<16} {threads:>3} {r['median_s']:>10.4f} "
          f"{ms:>11.2f} [{row['p10_ms']:.2f}-{row['p90_ms']:.2f}] {row['gflops']:9.2f}",
          flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", default="1", help="comma list of torch.set_num_threads values")
    ap.add_argument("--min-time", type=float, default=1.0,
                    help="seconds of timed samples per measurement (after warm-up)")
    ap.add_argument("--quick", action="store_true",
                    help="smoke test: min-time 0.2, 1 warm-up update, at least 3 samples")
    ap.add_argument("--malloc", choices=["tuned", "default"], default="tuned")
    ap.add_argument("--instructor", default="plain",
                    help="comma list of plain|factored (first-layer form of the instructor)")
    ap.add_argument("--json", default=None, help="write the results as JSON to PATH")
    args = ap.parse_args()
    min_time = 0.2 if args.quick else args.min_time
    warmup, min_samples = (1, 3) if args.quick else (3, 21)
    modes = args.instructor.split(",")
    for m in modes:
        if m not in ("plain", "factored"):
            ap.error(f"--instructor: unknown mode {m!r}")

    meta = {
        "torch": torch.__version__, "numpy": np.__version__, "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "blas": "MKL" if torch.backends.mkl.is_available() else "?",
        "mkldnn": torch.backends.mkldnn.is_available(),
        "parallel_backend": "OpenMP" if "OpenMP" in torch.__config__.parallel_info() else "?",
        "dtype": str(DTYPE), "min_time_s": min_time, "warmup": warmup,
        "min_samples": min_samples, "timer": "time.perf_counter, median", "malloc": args.malloc,
        "shapes": {"B": B, "T": T, "n_agents": N_AGENTS, "n_actions": N_ACTIONS,
                   "obs_dim": OBS_DIM, "state_dim": STATE_DIM, "density": DENSITY},
        "env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                               "KMP_AFFINITY", "MALLOC_MMAP_THRESHOLD_",
                                               "MALLOC_TRIM_THRESHOLD_")},
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    print(f"# torch {meta['torch']}  capability={meta['cpu_capability']}  blas={meta['blas']}  "
          f"min_time={min_time}s  malloc={args.malloc}")
    print(f"# QMIX-OVI update, predator-prey: B={B} T={T} (+1) n={N_AGENTS} |A|={N_ACTIONS} "
          f"obs={OBS_DIM} state={STATE_DIM}, float32")
    print(f"{'section':<13} {'config':<10} {'mode':<16} {'thr':>3} {'median_s':>10} "
          f"{'median_ms':>11} [p10-p90 ms] {'GFLOP/s':>9}")
    batch = make_batch(0)
    results = []
    for th in [int(x) for x in args.threads.split(",")]:
        torch.set_num_threads(th)
        assert torch.get_num_threads() == th
        for mode in modes:
            learner = QmixOviLearner(seed=0, instructor_mode=mode)
            first = learner.update(batch)  # also a sanity check of the loss
            for k, v in first.items():
                if not np.isfinite(v):
                    raise SystemExit(f"non-finite {k} = {v}")
            flops, parts = update_flops(mode == "factored")
            reports = []
            r = time_fn(lambda: reports.append(learner.update(batch)), min_time,
                        warmup=warmup, min_samples=min_samples)
            add(results, "predprey", f"instr_{mode}", th, r, flops,
                extra={"flops_parts": parts, "first_update": first, "last_update": reports[-1]})
            print("#   first update: " + "  ".join(f"{k}={v:.4g}" for k, v in first.items()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "results": results}, f, indent=1)
        print(f"# wrote {args.json}")


if __name__ == "__main__":
    main()
