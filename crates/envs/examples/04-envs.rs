//! Chapter 4 of the docs, runnable: relative overgeneralisation in the two environments.
//!
//! ```text
//! cargo run --example 04-envs -p ovi-envs
//! ```
//!
//! 1. The paper's matrix game: each action's value against a uniformly random partner,
//!    measured by stepping the environment, next to its optimistic value.
//! 2. Predator–prey: random-policy rollouts for the paper's punishment sweep.
//! 3. Predator–prey: the counterfactual gain of *catch* over *stay* for a predator next to a
//!    prey while its partners act at random — negative, which is the trap.

use ovi_envs::{rollout, Action, Env, MatrixGame, Policy, PredPrey, PredPreyConfig, RandomPolicy};

fn matrix_game() {
    println!("== Matrix game (paper, Table 1a) ==");
    let mut game = MatrixGame::ovi();
    let n = game.n_actions();
    for a in 0..n {
        // Average over the partner's actions, each played once: a uniform partner.
        let mut rewards = Vec::with_capacity(n);
        for b in 0..n {
            game.reset(0);
            rewards.push(
                game.step(&[a, b])
                    .expect("every action is available")
                    .reward,
            );
        }
        let uniform = rewards.iter().sum::<f64>() / n as f64;
        let optimistic = rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        println!(
            "agent 0 plays a{}: rewards {rewards:?}  uniform-partner average {uniform:+.2}  optimistic {optimistic:+.0}",
            a + 1
        );
        debug_assert_eq!(uniform, game.payoff().average_projection(0, a));
    }
    println!("-> averaging prefers a2/a3 (-2.00 > -5.33); optimism prefers a1 (8 > 6).\n");
}

fn punishment_sweep() {
    println!("== Predator-prey, random policy, 20 episodes per punishment ==");
    for punishment in [0.0, -0.5, -1.0, -1.5, -2.0] {
        let cfg = PredPreyConfig {
            mis_capture_punishment: punishment,
            ..PredPreyConfig::default()
        };
        let mut env = PredPrey::new(cfg).expect("a valid config");
        let mut policy = RandomPolicy::new(1);
        let s = rollout(&mut env, &mut policy, 20, 0).expect("random actions are available");
        println!(
            "punishment {punishment:+.1}: return {:+7.2} ± {:5.2}  captures {:.2}  mis-captures {:5.2}  length {:.0}",
            s.return_mean,
            s.return_stderr.unwrap_or(0.0),
            s.captures_mean,
            s.mis_captures_mean,
            s.episode_length_mean
        );
    }
    println!();
}

fn catch_versus_stay() {
    println!("== Predator-prey: is `catch` worth it against random partners? ==");
    let mut env = PredPrey::new(PredPreyConfig::default()).expect("the default config");
    let mut policy = RandomPolicy::new(2);
    let mut joint = vec![0; env.n_agents()];
    let (mut samples, mut gain, mut joint_captures) = (0usize, 0.0f64, 0usize);
    let mut seed = 0;
    while samples < 5000 {
        env.reset(seed);
        seed += 1;
        loop {
            policy.act(&env, &mut joint);
            if env.is_available(0, Action::Catch) {
                // Same state, same RNG, same partners: only agent 0's choice differs.
                let (mut caught, mut stayed) = (env.clone(), env.clone());
                joint[0] = Action::Catch.index();
                let r_catch = caught.step(&joint).expect("catch is available").reward;
                joint[0] = Action::Stay.index();
                let r_stay = stayed.step(&joint).expect("stay is available").reward;
                gain += r_catch - r_stay;
                joint_captures += usize::from(caught.is_frozen(0));
                samples += 1;
            }
            if env
                .step(&joint)
                .expect("random actions are available")
                .done()
            {
                break;
            }
        }
    }
    let p = joint_captures as f64 / samples as f64;
    println!(
        "{samples} states with a prey next to agent 0: E[r | catch] - E[r | stay] = {:+.2}",
        gain / samples as f64
    );
    println!(
        "a partner joined the catch in {:.1}% of them; catching pays only above 1/6 = 16.7%",
        100.0 * p
    );
}

fn main() {
    matrix_game();
    punishment_sweep();
    catch_versus_stay();
}
