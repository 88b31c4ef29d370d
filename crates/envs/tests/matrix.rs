//! Matrix games: payoffs, one-step episodes, constant observations, projections.

use approx::assert_abs_diff_eq;
use ovi_envs::{Env, EnvConfig, EnvError, MatrixConfig, MatrixGame, Payoff};

#[test]
fn ovi_game_pays_table_1a_and_every_step_is_terminal() {
    let mut g = MatrixGame::ovi();
    let table = [[8.0, -12.0, -12.0], [-12.0, 6.0, 0.0], [-12.0, 0.0, 6.0]];
    for (a, row) in table.iter().enumerate() {
        for (b, &r) in row.iter().enumerate() {
            g.reset(a as u64);
            let out = g.step(&[a, b]).unwrap();
            assert_eq!(out.reward, r);
            assert!(out.terminated && !out.episode_limit);
            assert_eq!(g.step(&[a, b]), Err(EnvError::EpisodeOver));
        }
    }
    assert_eq!(g.episode_limit(), 1);
}

#[test]
fn obs_and_state_are_constant_ones_and_every_action_is_available() {
    let mut g = MatrixGame::ovi();
    g.reset(0);
    assert_eq!(g.obs(1), vec![1.0; 5]);
    assert_eq!(g.state(), vec![1.0; 5]);
    assert_eq!(g.avail_actions(0), vec![true; 3]);
    let cfg = MatrixConfig {
        obs_dim: 2,
        state_dim: 7,
        ..MatrixConfig::from_payoff(&Payoff::ovi())
    };
    let g = cfg.build().unwrap();
    assert_eq!((g.obs_dim(), g.state_dim()), (2, 7));
}

#[test]
fn instructor_prefers_a1_under_optimism_but_uniform_partner_prefers_a2() {
    // The RO trap of the paper's game, computed from the env's own table.
    let p = MatrixGame::ovi().payoff().clone();
    for agent in 0..2 {
        assert_abs_diff_eq!(p.average_projection(agent, 0), -16.0 / 3.0, epsilon = 1e-12);
        assert_eq!(p.average_projection(agent, 1), -2.0);
        assert_eq!(p.average_projection(agent, 2), -2.0);
        assert_eq!(p.optimistic_projection(agent, 0), 8.0);
        assert_eq!(p.optimistic_projection(agent, 1), 6.0);
    }
    let q = Payoff::qtran();
    assert_abs_diff_eq!(q.average_projection(0, 0), -16.0 / 3.0, epsilon = 1e-12);
    assert_eq!(q.average_projection(0, 1), -4.0);
}

#[test]
fn a_three_agent_game_from_toml_indexes_agent_zero_slowest() {
    let text = "[env]\nkind = \"matrix\"\npayoff = [[[0, 1], [2, 3]], [[4, 5], [6, 7]]]\n";
    let cfg = EnvConfig::from_toml_str(text, "<string>").unwrap();
    let mut env = cfg.build().unwrap();
    assert_eq!((env.n_agents(), env.n_actions()), (3, 2));
    for flat in 0..8usize {
        let joint = [flat >> 2 & 1, flat >> 1 & 1, flat & 1];
        env.reset(0);
        assert_eq!(env.step(&joint).unwrap().reward, flat as f64);
    }
    env.reset(0);
    assert_eq!(
        env.step(&[0, 2, 0]),
        Err(EnvError::ActionOutOfRange {
            agent: 1,
            action: 2,
            n_actions: 2
        })
    );
    assert!(matches!(
        env.step(&[0, 0]),
        Err(EnvError::WrongActionCount { .. })
    ));
}

#[test]
fn payoff_round_trips_through_nested_arrays() {
    let p = Payoff::ovi();
    assert_eq!(Payoff::from_nested("payoff", &p.to_nested()).unwrap(), p);
    let mut joint = [0; 2];
    p.unravel(5, &mut joint);
    assert_eq!(joint, [1, 2]);
    assert_eq!(p.get(&joint), 0.0);
}
