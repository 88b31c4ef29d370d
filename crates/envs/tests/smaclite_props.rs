//! Properties of SMAC-lite under arbitrary sequences of available actions, on every map.

use ovi_envs::smaclite::{SmacLite, SmacliteConfig, MAP_NAMES};
use ovi_envs::Env;
use proptest::prelude::*;

/// Picks, for each agent, the `choice`-th available action (modulo their number).
fn pick(env: &SmacLite, choices: &[u8], t: usize, joint: &mut [usize]) {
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
fn check_invariants(env: &SmacLite) {
    for u in env.world().units() {
        let s = u.stats();
        assert!(u.pos.is_finite() && u.vel.is_finite());
        assert!((0.0..=s.hp).contains(&u.hp) && (0.0..=s.shield).contains(&u.shield));
        assert!((0.0..=s.cooldown).contains(&u.cooldown));
        assert!(u.vel.norm() <= s.speed + 1e-9, "speed limit");
    }
    let d = env.dims();
    for i in 0..d.n_agents {
        assert!(env.obs(i).iter().all(|v| (-1.0..=1.0).contains(v)));
    }
    assert!(env.state().iter().all(|v| (-1.0..=1.0).contains(v)));
    let info = env.info();
    assert!(info.dead_allies <= d.n_agents && info.dead_enemies <= d.n_enemies);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn random_available_actions_never_panic_and_keep_the_world_valid(
        map in 0..MAP_NAMES.len(),
        seed in any::<u64>(),
        choices in proptest::collection::vec(any::<u8>(), 1..64),
        tps in prop_oneof![Just(16.0), Just(22.4), 4.0f64..40.0],
    ) {
        let cfg = SmacliteConfig { tps, ..SmacliteConfig::new(MAP_NAMES[map]) };
        let mut env = cfg.build().unwrap();
        env.reset(seed);
        let mut joint = vec![0; env.n_agents()];
        let mut ret = 0.0;
        for t in 0..env.episode_limit() {
            check_invariants(&env);
            pick(&env, &choices, t, &mut joint);
            let out = env.step(&joint).unwrap();
            prop_assert!(out.reward >= 0.0 && out.reward.is_finite());
            ret += out.reward;
            if out.done() {
                prop_assert!(out.terminated);
                prop_assert_eq!(env.info().battle_won, env.world().alive_count(ovi_envs::smaclite::Team::Enemy) == 0);
                break;
            }
        }
        check_invariants(&env);
        // Shields may regenerate and be shot off again, so allow a little over 20.
        prop_assert!(ret <= 20.0 * 1.2, "return {}", ret);
    }
}
