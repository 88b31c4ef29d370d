//! Per-term gradient routing: which networks each loss term may move and which it must.
//!
//! A gradient bug that leaves the loss value alone (a deleted stop-gradient, a term cut
//! from a network, a constant that became a variable) is invisible to the loss checks of
//! `losses_by_hand.rs`. Here every learner's loss is built once on a small batch and every
//! reported term differentiated alone ([`term_gradients`]); for every component
//! (`agent.`, `mixer.`, `central_agent.`, …) the term's gradient must be exactly zero
//! where the equations put a constant in the way, and non-zero where they do not
//! (docs/reference/algorithms.md §2–§4):
//!
//! - a TD regression on `y` moves the network it regresses and nothing that built `y`;
//! - CW/OW-QMIX's weight and OVI's ω, wᵢ are constants: `loss_qmix`/`loss_g` move the
//!   agents and the mixer, never the central `Q*` / `Q_jt`;
//! - QTRAN's `L_opt`, `L_nopt` see `sg(Q_jt)`: they move the agents and `V`, never the
//!   joint network's `Q` and encoder; `L_td` never moves `V`;
//! - QPLEX-OVI's KL holds the instructors' policy constant: it moves the agents only;
//! - OVI's `L_opt` moves the instructors only.
//!
//! The total's gradient must also be the learner's weighted sum of the terms' gradients.
//! "Exactly zero" is bitwise: the tape adds no contribution where a term does not reach a
//! parameter, in either precision.

use ovi_algo::batch::Batch;
use ovi_algo::config::{Algo, JointKind, LearnerConfig};
use ovi_algo::learner::inspect::{term_gradients, TermGradients};
use ovi_algo::learner::{factored::Factored, ovi::Ovi, qtran::Qtran, wqmix::Wqmix};
use ovi_algo::learner::{Driver, Learner};
use ovi_nn::{Grads, ParamStore};

mod small_batch;
use small_batch::{batch, cfg, spec, val};

/// The learner with its targets moved away from the online networks.
fn driver<L: Learner<Batch = Batch>>(cfg: &LearnerConfig) -> Driver<L> {
    let mut d = Driver::<L>::new(cfg, spec(), 3);
    for (k, v) in d.target_mut().values_mut().enumerate() {
        v.mapv_inplace(|x| x + 0.1 * val(7000 + k));
    }
    d
}

/// The squared norm of a term's gradient over the parameters under `prefix`.
fn norm2(params: &ParamStore, g: &Grads, prefix: &str) -> f64 {
    params
        .iter()
        .filter(|(_, p)| p.name.starts_with(prefix))
        .map(|(id, _)| g.get(id).iter().map(|&x| (x as f64).powi(2)).sum::<f64>())
        .sum()
}

/// Every component prefix of the store (`agent.`, `mixer.Q.`, …) at `depth` dots.
fn components(params: &ParamStore) -> Vec<String> {
    let mut v: Vec<String> = params
        .iter()
        .map(|(_, p)| {
            let top = p.name.split('.').next().unwrap();
            format!("{top}.")
        })
        .collect();
    v.dedup();
    v
}

/// The routing of one term: the prefixes it must move; every other component of the
/// store (and every prefix of `never`) must get exactly zero.
struct Route<'a> {
    term: &'a str,
    must: &'a [&'a str],
    never: &'a [&'a str],
}

fn check_routes(name: &str, params: &ParamStore, g: &TermGradients, routes: &[Route<'_>]) {
    let reported: Vec<&str> = g.report.terms.iter().map(|(n, _)| *n).collect();
    let routed: Vec<&str> = routes.iter().map(|r| r.term).collect();
    assert_eq!(
        reported
            .iter()
            .filter(|n| **n != "loss")
            .collect::<Vec<_>>(),
        routed.iter().collect::<Vec<_>>(),
        "{name}: every reported term has a route"
    );
    for r in routes {
        let grads = g.term(r.term).unwrap();
        for must in r.must {
            let n = norm2(params, grads, must);
            assert!(
                n > 1e-12,
                "{name}: `{}` must move `{must}` (|g|² = {n:e})",
                r.term
            );
        }
        for c in components(params) {
            let covered = r.must.iter().any(|m| m.starts_with(&c) || c.starts_with(m));
            if !covered {
                let n = norm2(params, grads, &c);
                assert!(
                    n == 0.0,
                    "{name}: `{}` must not move `{c}` (|g|² = {n:e})",
                    r.term
                );
            }
        }
        for never in r.never {
            let n = norm2(params, grads, never);
            assert!(
                n == 0.0,
                "{name}: `{}` must not move `{never}` (|g|² = {n:e})",
                r.term
            );
        }
    }
}

/// The total's gradient is `Σ c_k·grad(term_k)`; its value is `Σ c_k·term_k`.
fn check_sum(name: &str, g: &TermGradients, coefs: &[(&str, f64)]) {
    let tol = if cfg!(feature = "f64") { 1e-12 } else { 1e-5 };
    let total = g.value("loss").unwrap();
    let sum: f64 = coefs.iter().map(|&(t, c)| c * g.value(t).unwrap()).sum();
    assert!(
        (total - sum).abs() <= tol * total.abs().max(1.0),
        "{name}: {total} vs {sum}"
    );
    let gt = g.term("loss").unwrap();
    let scale = gt.global_norm() as f64;
    for (k, m) in gt.0.iter().enumerate() {
        for (i, &x) in m.iter().enumerate() {
            let s: f64 = coefs
                .iter()
                .map(|&(t, c)| c * g.term(t).unwrap().0[k].iter().nth(i).copied().unwrap() as f64)
                .sum();
            assert!(
                (x as f64 - s).abs() <= tol * scale.max(1.0),
                "{name}: grad of the total [{k}][{i}] {x} vs Σ terms {s}"
            );
        }
    }
}

fn run<L: Learner<Batch = Batch>>(cfg: &LearnerConfig) -> (ParamStore, TermGradients) {
    run_with::<L>(cfg, |_| {})
}

fn run_with<L: Learner<Batch = Batch>>(
    cfg: &LearnerConfig,
    tweak: impl FnOnce(&mut ParamStore),
) -> (ParamStore, TermGradients) {
    let mut d = driver::<L>(cfg);
    tweak(d.params_mut());
    let g = term_gradients(&d, &batch()).expect("finite");
    (d.params().clone(), g)
}

#[test]
fn vdn_td_moves_only_the_agents() {
    let (p, g) = run::<Factored>(&cfg(Algo::Vdn));
    check_routes(
        "vdn",
        &p,
        &g,
        &[Route {
            term: "loss_td",
            must: &["agent."],
            never: &[],
        }],
    );
    check_sum("vdn", &g, &[("loss_td", 1.0)]);
}

#[test]
fn qmix_and_qplex_td_move_the_agents_and_the_mixer() {
    for algo in [Algo::Qmix, Algo::Qplex] {
        let (p, g) = run::<Factored>(&cfg(algo));
        let routes = [Route {
            term: "loss_td",
            must: &["agent.", "mixer."],
            never: &[],
        }];
        check_routes(algo.name(), &p, &g, &routes);
        check_sum(algo.name(), &g, &[("loss_td", 1.0)]);
    }
}

#[test]
fn qplex_lambda_learns_only_through_the_advantage_and_the_attention_is_reached() {
    // The attention (si_weight) is reached by the TD loss: λ multiplies the (detached)
    // advantages. The transformation w, v is reached as well.
    let (p, g) = run::<Factored>(&cfg(Algo::Qplex));
    let td = g.term("loss_td").unwrap();
    for part in ["mixer.si_weight.", "mixer.hyper_w_final.", "mixer.V."] {
        assert!(
            norm2(&p, td, part) > 1e-12,
            "qplex: loss_td must reach {part}"
        );
    }
}

#[test]
fn weighted_qmix_weights_are_constants_and_q_star_learns_only_from_its_own_regression() {
    for algo in [Algo::CwQmix, Algo::OwQmix] {
        let (p, g) = run::<Wqmix>(&cfg(algo));
        let routes = [
            Route {
                term: "loss_qmix",
                must: &["agent.", "mixer."],
                never: &[],
            },
            Route {
                term: "loss_central",
                must: &["central_agent.", "central_mixer."],
                never: &[],
            },
        ];
        check_routes(algo.name(), &p, &g, &routes);
        check_sum(
            algo.name(),
            &g,
            &[("loss_qmix", 1.0), ("loss_central", 1.0)],
        );
    }
}

#[test]
fn qtran_opt_and_nopt_see_a_stopped_joint_value() {
    // V(s)'s output bias pushed down, so that Σ qᵢ − Q_jt + V < 0 on some samples and
    // L_nopt's min(0, ·) is active.
    let (p, g) = run_with::<Qtran>(&cfg(Algo::Qtran), |p| {
        let last_v_bias = p
            .iter()
            .filter(|(_, q)| q.name.starts_with("mixer.V.") && q.name.ends_with("bias"))
            .map(|(id, _)| id)
            .last()
            .unwrap();
        p.value_mut(last_v_bias).mapv_inplace(|x| x - 3.0);
    });
    assert!(
        g.value("loss_nopt").unwrap() > 0.0,
        "the batch must make L_nopt active"
    );
    let routes = [
        Route {
            term: "loss_td",
            must: &["agent.", "mixer.Q.", "mixer.action_encoding."],
            never: &["mixer.V."],
        },
        Route {
            term: "loss_opt",
            must: &["agent.", "mixer.V."],
            never: &["mixer.Q.", "mixer.action_encoding."],
        },
        Route {
            term: "loss_nopt",
            must: &["agent.", "mixer.V."],
            never: &["mixer.Q.", "mixer.action_encoding."],
        },
    ];
    check_routes("qtran", &p, &g, &routes);
    check_sum(
        "qtran",
        &g,
        &[("loss_td", 1.0), ("loss_opt", 1.0), ("loss_nopt", 0.1)],
    );
}

fn ovi_cfg(algo: Algo, joint: JointKind) -> LearnerConfig {
    let mut c = cfg(algo);
    c.ovi.joint = joint;
    c
}

#[test]
fn qmix_ovi_terms_reach_only_their_own_networks() {
    for (joint, jt) in [
        (
            JointKind::CentralQ,
            &["central_agent.", "central_mixer."][..],
        ),
        (JointKind::Mlp, &["joint."][..]),
    ] {
        let (p, g) = run::<Ovi>(&ovi_cfg(Algo::QmixOvi, joint));
        let name = format!("qmix-ovi ({joint:?})");
        let routes = [
            Route {
                term: "loss_td_jt",
                must: jt,
                never: &["agent.", "mixer.", "instructor."],
            },
            Route {
                term: "loss_g",
                must: &["agent.", "mixer."],
                never: &["instructor."],
            },
            Route {
                term: "loss_opt",
                must: &["instructor."],
                never: &["agent.", "mixer."],
            },
        ];
        check_routes(&name, &p, &g, &routes);
        check_sum(
            &name,
            &g,
            &[("loss_td_jt", 1.0), ("loss_g", 1.0), ("loss_opt", 1.0)],
        );
    }
}

#[test]
fn qplex_ovi_kl_reaches_the_agents_and_not_the_instructors() {
    for (joint, jt) in [
        (
            JointKind::CentralQ,
            &["central_agent.", "central_mixer."][..],
        ),
        (JointKind::Mlp, &["joint."][..]),
    ] {
        let (p, g) = run::<Ovi>(&ovi_cfg(Algo::QplexOvi, joint));
        let name = format!("qplex-ovi ({joint:?})");
        let routes = [
            Route {
                term: "loss_td",
                must: &["agent.", "mixer."],
                never: &["instructor."],
            },
            Route {
                term: "loss_td_jt",
                must: jt,
                never: &["agent.", "mixer.", "instructor."],
            },
            Route {
                term: "loss_l",
                must: &["agent."],
                never: &["mixer.", "instructor."],
            },
            Route {
                term: "loss_opt",
                must: &["instructor."],
                never: &["agent.", "mixer."],
            },
        ];
        check_routes(&name, &p, &g, &routes);
        let coefs = [
            ("loss_td", 1.0),
            ("loss_td_jt", 1.0),
            ("loss_l", 0.7),
            ("loss_opt", 1.0),
        ];
        check_sum(&name, &g, &coefs);
    }
}

#[test]
fn a_routing_check_fails_on_a_term_that_reaches_a_forbidden_network() {
    // Negative control: QMIX's TD loss does reach the mixer, so declaring it agent-only
    // must fail.
    let (p, g) = run::<Factored>(&cfg(Algo::Qmix));
    let r = std::panic::catch_unwind(|| {
        check_routes(
            "qmix",
            &p,
            &g,
            &[Route {
                term: "loss_td",
                must: &["agent."],
                never: &[],
            }],
        );
    });
    assert!(r.is_err(), "the routing check accepted a wrong route");
    // And demanding a movement that the stop-gradient forbids fails too.
    let (p, g) = run::<Qtran>(&cfg(Algo::Qtran));
    let r = std::panic::catch_unwind(|| {
        let routes = [
            Route {
                term: "loss_td",
                must: &["agent.", "mixer."],
                never: &[],
            },
            Route {
                term: "loss_opt",
                must: &["mixer.Q."],
                never: &[],
            },
            Route {
                term: "loss_nopt",
                must: &["agent.", "mixer."],
                never: &[],
            },
        ];
        check_routes("qtran", &p, &g, &routes);
    });
    assert!(r.is_err(), "the routing check demanded nothing");
}
