//! Properties of predator–prey under arbitrary sequences of available actions, on random
//! grid sizes and entity counts.

use ovi_envs::pred_prey::N_CHANNELS;
use ovi_envs::{Env, Occupant, Pos, PredPrey, PredPreyConfig, StepOutcome};
use proptest::prelude::*;

/// A small random (valid) configuration.
fn small_config() -> impl Strategy<Value = PredPreyConfig> {
    (
        1usize..7,
        1usize..7,
        1usize..6,
        1usize..6,
        0usize..4,
        1usize..40,
    )
        .prop_filter(
            "entities must fit on the grid",
            |&(rows, cols, a, p, _, _)| a + p <= rows * cols,
        )
        .prop_map(
            |(rows, cols, n_agents, n_prey, obs_half_width, episode_limit)| PredPreyConfig {
                rows,
                cols,
                n_agents,
                n_prey,
                obs_half_width,
                episode_limit,
                ..PredPreyConfig::default()
            },
        )
}

/// Picks, for each agent, the `choice`-th available action (modulo their number).
fn pick(env: &PredPrey, choices: &[u8], t: usize, joint: &mut [usize]) {
    let n = joint.len();
    for (i, slot) in joint.iter_mut().enumerate() {
        let avail: Vec<usize> = env
            .avail_actions(i)
            .iter()
            .enumerate()
            .filter(|(_, &m)| m)
            .map(|(a, _)| a)
            .collect();
        assert!(!avail.is_empty(), "agent {i} has no available action");
        let c = choices[(t * n + i) % choices.len()] as usize;
        *slot = avail[c % avail.len()];
    }
}

/// Everything that must hold in every reachable state.
fn check_invariants(env: &PredPrey) {
    let cfg = env.config();
    let mut occupied = 0;
    for i in 0..cfg.n_agents {
        if let Some(q) = env.agent_pos(i) {
            assert!(
                q.row < cfg.rows && q.col < cfg.cols,
                "agent {i} off the grid"
            );
            assert_eq!(env.occupant(q), Occupant::Agent(i as u32));
            occupied += 1;
        }
    }
    for j in 0..cfg.n_prey {
        if let Some(q) = env.prey_pos(j) {
            assert!(
                q.row < cfg.rows && q.col < cfg.cols,
                "prey {j} off the grid"
            );
            assert_eq!(env.occupant(q), Occupant::Prey(j as u32));
            occupied += 1;
        }
    }
    // Each live entity owns its cell and no other cell is marked: no cell is shared.
    let marked = (0..cfg.rows)
        .flat_map(|r| (0..cfg.cols).map(move |c| Pos::new(r, c)))
        .filter(|&q| env.occupant(q) != Occupant::Empty)
        .count();
    assert_eq!(marked, occupied);
    assert_eq!(occupied, env.live_agents() + env.prey_left());

    let w = 2 * cfg.obs_half_width + 1;
    for i in 0..cfg.n_agents {
        let o = env.obs(i);
        assert_eq!(o.len(), w * w * N_CHANNELS);
        assert!(o.iter().all(|&x| x == 0.0 || x == 1.0));
        assert!(o.iter().skip(2).step_by(N_CHANNELS).all(|&x| x == 0.0));
        if env.is_frozen(i) {
            assert!(o.iter().all(|&x| x == 0.0));
        } else {
            // The observer sees itself at the centre of its window.
            let centre = (cfg.obs_half_width * w + cfg.obs_half_width) * N_CHANNELS;
            assert_eq!(o[centre], 1.0);
        }
        let mask = env.avail_actions(i);
        assert_eq!(mask.len(), 6);
        assert!(mask[4], "stay is always available");
    }
    let s = env.state();
    assert_eq!(s.len(), cfg.rows * cfg.cols * N_CHANNELS);
    assert!(s.iter().all(|&x| x == 0.0 || x == 1.0));
    let agents: f32 = s.iter().step_by(N_CHANNELS).sum();
    let prey: f32 = s.iter().skip(1).step_by(N_CHANNELS).sum();
    assert_eq!(agents as usize, env.live_agents());
    assert_eq!(prey as usize, env.prey_left());

    let info = env.info();
    assert_eq!(info.captures, cfg.n_prey - env.prey_left());
    assert_eq!(info.frozen_agents, cfg.n_agents - env.live_agents());
    assert!(info.frozen_agents >= 2 * info.captures);
}

/// Runs one episode; returns every step's outcome and state.
fn run(
    cfg: &PredPreyConfig,
    seed: u64,
    choices: &[u8],
    check: bool,
) -> Vec<(StepOutcome, Vec<f32>)> {
    let mut env = PredPrey::new(cfg.clone()).unwrap();
    env.reset(seed);
    if check {
        check_invariants(&env);
    }
    let mut joint = vec![0; cfg.n_agents];
    let mut trace = Vec::new();
    let mut frozen_before = vec![false; cfg.n_agents];
    for t in 0.. {
        pick(&env, choices, t, &mut joint);
        let out = env.step(&joint).expect("available actions are accepted");
        if check {
            check_invariants(&env);
            for (i, was) in frozen_before.iter_mut().enumerate() {
                assert!(!*was || env.is_frozen(i), "frozen agent {i} came back");
                *was = env.is_frozen(i);
            }
            assert!(!(out.terminated && out.episode_limit));
            assert_eq!(
                out.episode_limit,
                !out.terminated && t + 1 == cfg.episode_limit
            );
        }
        trace.push((out, env.state()));
        if out.done() {
            break;
        }
    }
    assert!(trace.len() <= cfg.episode_limit);
    trace
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn random_available_actions_keep_every_invariant(
        cfg in small_config(),
        seed in any::<u64>(),
        choices in prop::collection::vec(any::<u8>(), 1..64),
    ) {
        run(&cfg, seed, &choices, true);
    }

    #[test]
    fn the_same_seed_and_actions_replay_the_same_episode(
        cfg in small_config(),
        seed in any::<u64>(),
        choices in prop::collection::vec(any::<u8>(), 1..64),
    ) {
        prop_assert_eq!(run(&cfg, seed, &choices, false), run(&cfg, seed, &choices, false));
    }

    #[test]
    fn the_paper_game_never_pays_more_than_40(
        seed in any::<u64>(),
        choices in prop::collection::vec(any::<u8>(), 1..64),
    ) {
        let cfg = PredPreyConfig::default();
        let trace = run(&cfg, seed, &choices, true);
        let ret: f64 = trace.iter().map(|(o, _)| o.reward).sum();
        prop_assert!(ret <= 40.0);
    }

    #[test]
    fn without_punishment_the_return_is_ten_per_capture(
        seed in any::<u64>(),
        choices in prop::collection::vec(any::<u8>(), 1..64),
    ) {
        let cfg = PredPreyConfig { mis_capture_punishment: 0.0, ..PredPreyConfig::default() };
        let mut env = PredPrey::new(cfg).unwrap();
        env.reset(seed);
        let mut joint = vec![0; 8];
        let mut ret = 0.0;
        for t in 0.. {
            pick(&env, &choices, t, &mut joint);
            let out = env.step(&joint).unwrap();
            ret += out.reward;
            if out.done() { break; }
        }
        prop_assert_eq!(ret, 10.0 * env.info().captures as f64);
        prop_assert!(env.info().captures <= 4);
    }
}
