//! QPLEX's duplex dueling mixer (the `DMAQ` general mixer with the λ attention head,
//! algorithms.md §2).
//!
//! Transformation: `Q'ᵢ = wᵢ(s)·qᵢ + vᵢ(s)`, `V'ᵢ = wᵢ(s)·maxₐ Qᵢ + vᵢ(s)` with
//! `wᵢ = |hyper_w_final(s)|ᵢ + 1e-10`. Attention:
//! `λᵢ(s, a) = Σₖ (|fₖ(s)| + 1e-10)·σ(gₖ(s))ᵢ·σ(hₖ([s, a]))ᵢ > 0`. Then
//!
//! `Q_tot = Σᵢ Q'ᵢ + Σᵢ (λᵢ − 1)·sg(Q'ᵢ − V'ᵢ)`,
//!
//! numerically `V_tot + A_tot` with `A_tot = Σᵢ λᵢ (Q'ᵢ − V'ᵢ)`. The stop-gradient `sg`
//! makes the agents and the transformation learn as if λ = 1; only λ's networks learn
//! through the advantage term.

use crate::fused::{mlp_rest, shared_input, Affine};
use crate::infer::{expect_in, expect_out, join, mlp};
use crate::ShapeError;
use ovi_nn::{init::NnRng, Bound, Mlp, ParamStore};
use ovi_tape::{Tape, Var};

/// The widths of a [`QplexMixer`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QplexConfig {
    /// Number of agents `n`.
    pub n_agents: usize,
    /// Actions per agent `|A|`.
    pub n_actions: usize,
    /// State dimension `S`.
    pub state_dim: usize,
    /// Hidden width of the transformation networks (64).
    pub hypernet_embed: usize,
    /// Number of attention heads `K` (`num_kernel`).
    pub num_kernel: usize,
    /// Depth of each attention network: 1 (Linear), 2 or 3 (`adv_hypernet_layers`).
    pub adv_hypernet_layers: usize,
    /// Hidden width of the attention networks (64).
    pub adv_hypernet_embed: usize,
}

impl QplexConfig {
    /// The defaults for larger tasks (4 kernels, 1 layer); matrix games use 10 and 3.
    pub fn new(n_agents: usize, n_actions: usize, state_dim: usize) -> Self {
        QplexConfig {
            n_agents,
            n_actions,
            state_dim,
            hypernet_embed: 64,
            num_kernel: 4,
            adv_hypernet_layers: 1,
            adv_hypernet_embed: 64,
        }
    }
}

/// The QPLEX mixing network.
#[derive(Clone, Debug)]
pub struct QplexMixer {
    /// `hyper_w_final: S → H → n`, the positive weights `wᵢ(s)`.
    pub hyper_w_final: Mlp,
    /// `V: S → H → n`, the biases `vᵢ(s)`.
    pub v: Mlp,
    /// `fₖ: S → 1` (`si_weight.key_extractors.k`).
    pub keys: Vec<Mlp>,
    /// `gₖ: S → n` (`si_weight.agents_extractors.k`).
    pub agents: Vec<Mlp>,
    /// `hₖ: S + n|A| → n` (`si_weight.action_extractors.k`).
    pub actions: Vec<Mlp>,
    /// The widths.
    pub config: QplexConfig,
}

impl QplexMixer {
    /// Registers a mixer under `prefix` (`""`: the bare PyTorch names, `V.0.weight`, …).
    pub fn new(store: &mut ParamStore, prefix: &str, c: QplexConfig, rng: &mut NnRng) -> Self {
        assert!(
            matches!(c.adv_hypernet_layers, 1..=3),
            "adv_hypernet_layers must be 1, 2 or 3"
        );
        let (s, n, h) = (c.state_dim, c.n_agents, c.hypernet_embed);
        let hyper_w_final = Mlp::new(store, &join(prefix, "hyper_w_final"), &[s, h, n], rng);
        let v = Mlp::new(store, &join(prefix, "V"), &[s, h, n], rng);
        let sizes = |inp: usize, out: usize| {
            let mut v = vec![inp];
            v.extend(std::iter::repeat_n(
                c.adv_hypernet_embed,
                c.adv_hypernet_layers - 1,
            ));
            v.push(out);
            v
        };
        let (mut keys, mut agents, mut actions) = (Vec::new(), Vec::new(), Vec::new());
        let si = join(prefix, "si_weight");
        for k in 0..c.num_kernel {
            keys.push(Mlp::new(
                store,
                &format!("{si}.key_extractors.{k}"),
                &sizes(s, 1),
                rng,
            ));
            agents.push(Mlp::new(
                store,
                &format!("{si}.agents_extractors.{k}"),
                &sizes(s, n),
                rng,
            ));
            actions.push(Mlp::new(
                store,
                &format!("{si}.action_extractors.{k}"),
                &sizes(s + n * c.n_actions, n),
                rng,
            ));
        }
        QplexMixer {
            hyper_w_final,
            v,
            keys,
            agents,
            actions,
            config: c,
        }
    }

    /// Rebuilds a mixer from weights in `store`, inferring every width and the number of
    /// kernels from the tensor shapes.
    pub fn from_store(store: &ParamStore, prefix: &str) -> Result<Self, ShapeError> {
        let pw = join(prefix, "hyper_w_final");
        let hyper_w_final = mlp(store, &pw)?;
        let (s, n) = (hyper_w_final.in_dim(), hyper_w_final.out_dim());
        let pv = join(prefix, "V");
        let v = mlp(store, &pv)?;
        expect_in(&v, &pv, s)?;
        expect_out(&v, &pv, n)?;
        let si = join(prefix, "si_weight");
        let (mut keys, mut agents, mut actions) = (Vec::new(), Vec::new(), Vec::new());
        let mut n_actions = 0;
        let mut depth = 0;
        loop {
            let k = keys.len();
            let pk = format!("{si}.key_extractors.{k}");
            let exists = store.id(&format!("{pk}.weight")).is_some()
                || store.id(&format!("{pk}.0.weight")).is_some();
            if !exists {
                break;
            }
            let key = mlp(store, &pk)?;
            expect_in(&key, &pk, s)?;
            expect_out(&key, &pk, 1)?;
            let pa = format!("{si}.agents_extractors.{k}");
            let ag = mlp(store, &pa)?;
            expect_in(&ag, &pa, s)?;
            expect_out(&ag, &pa, n)?;
            let pc = format!("{si}.action_extractors.{k}");
            let ac = mlp(store, &pc)?;
            expect_out(&ac, &pc, n)?;
            let extra = ac.in_dim().checked_sub(s).filter(|e| *e > 0 && e % n == 0);
            let Some(extra) = extra else {
                return Err(ShapeError::Shape {
                    name: format!(
                        "{pc}{}",
                        if ac.layers.len() == 1 {
                            ".weight"
                        } else {
                            ".0.weight"
                        }
                    ),
                    found: vec![ac.layers[0].out_dim, ac.in_dim()],
                    expected: format!("[_, S + n·|A|] with S = {s}, n = {n}"),
                });
            };
            if k == 0 {
                n_actions = extra / n;
                depth = key.layers.len();
            } else if extra / n != n_actions {
                expect_in(&ac, &pc, s + n * n_actions)?;
            }
            keys.push(key);
            agents.push(ag);
            actions.push(ac);
        }
        if keys.is_empty() {
            return Err(ShapeError::Missing(format!("{si}.key_extractors.0.weight")));
        }
        let config = QplexConfig {
            n_agents: n,
            n_actions,
            state_dim: s,
            hypernet_embed: hyper_w_final.layers[0].out_dim,
            num_kernel: keys.len(),
            adv_hypernet_layers: depth,
            adv_hypernet_embed: if depth > 1 {
                keys[0].layers[0].out_dim
            } else {
                0
            },
        };
        Ok(QplexMixer {
            hyper_w_final,
            v,
            keys,
            agents,
            actions,
            config,
        })
    }

    /// `wᵢ(s) = |hyper_w_final(s)|ᵢ + 1e-10` and `vᵢ(s)`, each `B × n`.
    #[must_use = "returns (w, v)"]
    pub fn transformation(&self, t: &mut Tape, p: &Bound, states: Var) -> (Var, Var) {
        let firsts = [
            Affine::of(&self.hyper_w_final.layers[0], p),
            Affine::of(&self.v.layers[0], p),
        ];
        let outs = shared_input(t, states, &firsts);
        self.transformation_from(t, p, outs[0], outs[1])
    }

    fn transformation_from(
        &self,
        t: &mut Tape,
        p: &Bound,
        w_first: Var,
        v_first: Var,
    ) -> (Var, Var) {
        let w_raw = mlp_rest(t, p, &self.hyper_w_final, w_first);
        let w_abs = t.abs(w_raw);
        let w = t.add_scalar(w_abs, 1e-10);
        let v = mlp_rest(t, p, &self.v, v_first);
        (w, v)
    }

    /// The attention `λᵢ(s, a) = Σₖ (|fₖ(s)| + 1e-10)·σ(gₖ(s))ᵢ·σ(hₖ([s, a]))ᵢ`, `B × n`,
    /// for `actions: B × n|A|` one-hot joint actions. Always positive.
    #[must_use = "returns λ"]
    pub fn lambda(&self, t: &mut Tape, p: &Bound, states: Var, actions: Var) -> Var {
        let maps = self.attention_state_maps(t, p);
        let outs = shared_input(t, states, &maps);
        self.lambda_from(t, p, &outs, actions)
    }

    /// The first layers of fₖ, gₖ and the state part of hₖ, for every head `k`: hₖ's first
    /// weight `[W_s W_a]` acts on `[s, a]`, so `[s, a]·[W_s W_a]ᵀ = s·W_sᵀ + a·W_aᵀ` and its
    /// state part joins the other products on `s`.
    fn attention_state_maps(&self, t: &mut Tape, p: &Bound) -> Vec<Affine> {
        let s = self.config.state_dim;
        let mut maps = Vec::with_capacity(3 * self.keys.len());
        for ((f, g), h) in self.keys.iter().zip(&self.agents).zip(&self.actions) {
            maps.push(Affine::of(&f.layers[0], p));
            maps.push(Affine::of(&g.layers[0], p));
            let h0 = Affine::of(&h.layers[0], p);
            let w_s = t.slice_cols(h0.weight, 0, s);
            maps.push(Affine {
                weight: w_s,
                bias: h0.bias,
            });
        }
        maps
    }

    /// λ from the state products of [`Self::attention_state_maps`] (three per head).
    fn lambda_from(&self, t: &mut Tape, p: &Bound, outs: &[Var], actions: Var) -> Var {
        let s = self.config.state_dim;
        let na_total = t.shape(actions).1;
        // The action parts of every head's first layer, as one product.
        let w_a: Vec<Var> = self
            .actions
            .iter()
            .map(|h| {
                let w = p.var(h.layers[0].weight);
                t.slice_cols(w, s, s + na_total)
            })
            .collect();
        let action_maps: Vec<Affine> = w_a
            .iter()
            .map(|&w| Affine {
                weight: w,
                bias: None,
            })
            .collect();
        let action_outs = shared_input(t, actions, &action_maps);
        let mut lam: Option<Var> = None;
        for (k, ((f, g), h)) in self
            .keys
            .iter()
            .zip(&self.agents)
            .zip(&self.actions)
            .enumerate()
        {
            let fk = mlp_rest(t, p, f, outs[3 * k]);
            let fk = t.abs(fk);
            let fk = t.add_scalar(fk, 1e-10);
            let gk = mlp_rest(t, p, g, outs[3 * k + 1]);
            let gk = t.sigmoid(gk);
            let h_first = t.add(outs[3 * k + 2], action_outs[k]);
            let hk = mlp_rest(t, p, h, h_first);
            let hk = t.sigmoid(hk);
            let gh = t.mul(gk, hk);
            let head = t.mul(gh, fk); // fₖ: B × 1 broadcasts over agents
            lam = Some(match lam {
                None => head,
                Some(l) => t.add(l, head),
            });
        }
        lam.expect("at least one kernel")
    }

    /// `Q_tot` for chosen-action utilities `qs: B × n`, `states: B × S`, one-hot joint
    /// actions `actions: B × n|A|` and `max_q: B × n`, the (detached) maxima of each agent's
    /// utilities over its available actions. Returns `B × 1`.
    #[must_use = "forward returns Q_tot"]
    pub fn forward(
        &self,
        t: &mut Tape,
        p: &Bound,
        qs: Var,
        states: Var,
        actions: Var,
        max_q: Var,
    ) -> Var {
        // Every first layer that reads the state, in one product.
        let mut maps = vec![
            Affine::of(&self.hyper_w_final.layers[0], p),
            Affine::of(&self.v.layers[0], p),
        ];
        maps.extend(self.attention_state_maps(t, p));
        let outs = shared_input(t, states, &maps);
        let (w, v) = self.transformation_from(t, p, outs[0], outs[1]);
        let wq = t.mul(w, qs);
        let q_prime = t.add(wq, v);
        let max_q = t.detach(max_q);
        let wm = t.mul(w, max_q);
        let v_prime = t.add(wm, v);
        let adv = t.sub(q_prime, v_prime);
        let adv = t.detach(adv); // the stop-gradient on Q'ᵢ − V'ᵢ
        let lam = self.lambda_from(t, p, &outs[2..], actions);
        let lam_m1 = t.add_scalar(lam, -1.0);
        let weighted = t.mul(lam_m1, adv);
        let v_tot = t.sum_rows(q_prime);
        let a_tot = t.sum_rows(weighted);
        t.add(v_tot, a_tot)
    }
}
