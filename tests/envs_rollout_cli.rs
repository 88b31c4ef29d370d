//! `ovi rollout`: statistics of random rollouts and exit status 2 on bad env input.

use ovi_cli::cmd::rollout::{report, Args, PolicyKind};
use ovi_cli::main_with_args;

fn args(env: &str, episodes: usize, seed: u64) -> Args {
    Args {
        env: env.to_string(),
        policy: PolicyKind::Random,
        episodes,
        seed,
    }
}

#[test]
fn rollout_on_pred_prey_reports_captures_and_mis_captures() {
    let r = report(&args("pred-prey", 20, 3)).unwrap();
    assert_eq!((r.kind, r.episodes), ("pred_prey", 20));
    assert!(r.env_stats.captures_mean.is_some() && r.env_stats.mis_captures_mean.is_some());
    assert!(r.return_max <= 40.0);
    assert!(r.episode_length_mean >= 1.0 && r.episode_length_mean <= 200.0);
    assert!(r.return_stderr.unwrap() >= 0.0);
    // Random predators mostly catch alone: mis-captures dominate.
    assert!(r.env_stats.mis_captures_mean.unwrap() > r.env_stats.captures_mean.unwrap());
}

#[test]
fn rollout_on_smaclite_reports_the_win_rate_and_the_units_dead() {
    // Focus fire wins every 3m battle: all three enemies dead, and at least one of ours
    // standing, in every episode.
    let mut a = args("smaclite-3m", 10, 0);
    a.policy = PolicyKind::FocusFire;
    let s = report(&a).unwrap().env_stats;
    assert_eq!(s.win_rate, Some(1.0), "{s:?}");
    assert_eq!(s.dead_enemies_mean, Some(3.0), "{s:?}");
    assert!(s.dead_allies_mean.unwrap() < 3.0, "{s:?}");
    assert!(s.captures_mean.is_none());
    // Random play on 3m loses most battles: more of ours die than of theirs.
    let r = report(&args("smaclite-3m", 20, 1)).unwrap().env_stats;
    assert!(r.win_rate.unwrap() < 0.5, "{r:?}");
    assert!(
        r.dead_allies_mean.unwrap() > r.dead_enemies_mean.unwrap(),
        "{r:?}"
    );
    assert!(r.dead_allies_mean.unwrap() <= 3.0);
}

#[test]
fn rollout_is_reproducible_from_its_seed() {
    assert_eq!(
        report(&args("pred-prey", 5, 11)).unwrap(),
        report(&args("pred-prey", 5, 11)).unwrap()
    );
}

#[test]
fn rollout_on_the_matrix_game_averages_the_payoff_table() {
    // Uniform joint actions: the expected return is the table mean, −28/9 ≈ −3.11.
    let r = report(&args("matrix-ovi", 4000, 0)).unwrap();
    assert_eq!(r.episode_length_mean, 1.0);
    assert!(r.env_stats.captures_mean.is_none());
    let se = r.return_stderr.unwrap();
    assert!((r.return_mean + 28.0 / 9.0).abs() < 4.0 * se, "{r:?}");
    let one = report(&args("matrix-qtran", 1, 0)).unwrap();
    assert_eq!(one.return_stderr, None);
}

#[test]
fn bad_env_input_exits_with_status_2() {
    let code = |env: &str| main_with_args(["ovi", "rollout", "--env", env, "--episodes", "1"]);
    assert_eq!(code("no-such-preset"), 2);
    let dir = std::env::temp_dir().join(format!("ovi-envs-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[env]\nkind = \"pred_prey\"\nn_prey = 0\n").unwrap();
    assert_eq!(code(bad.to_str().unwrap()), 2);
    let err = report(&args(bad.to_str().unwrap(), 1, 0)).unwrap_err();
    assert!(err.to_string().contains("env.n_prey"), "{err}");
    std::fs::write(&bad, "[env]\nkind = \"matrix\"\npayoff = [[1, 2], [3]]\n").unwrap();
    assert_eq!(code(bad.to_str().unwrap()), 2);
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(
        main_with_args(["ovi", "rollout", "--env", "pred-prey", "--episodes", "0"]),
        2
    );
    assert_eq!(
        main_with_args(["ovi", "rollout", "--env", "matrix-ovi", "--episodes", "2"]),
        0
    );
}
