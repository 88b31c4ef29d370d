//! Config parsing and validation: every bad config is rejected with an error naming its key.

use ovi_envs::{preset, preset_toml, ConfigError, EnvConfig, PredPreyConfig, PRESET_NAMES};

/// Parses `body` as the inside of an `[env]` table and returns the error's key and text.
fn rejected(body: &str) -> (String, String) {
    let text = format!("[env]\n{body}\n");
    let err = EnvConfig::from_toml_str(&text, "test.toml").expect_err(body);
    let msg = err.to_string();
    (err.key().unwrap_or("<none>").to_string(), msg)
}

fn assert_rejected(body: &str, key: &str) {
    let (k, msg) = rejected(body);
    assert_eq!(k, key, "config {body:?} gave {msg}");
    assert!(msg.contains(key), "message should name {key}: {msg}");
}

#[test]
fn zero_agents_or_prey_are_rejected() {
    assert_rejected("kind = \"pred_prey\"\nn_agents = 0", "env.n_agents");
    assert_rejected("kind = \"pred_prey\"\nn_prey = 0", "env.n_prey");
    assert_rejected("kind = \"pred_prey\"\nrows = 0", "env.rows");
    assert_rejected("kind = \"pred_prey\"\ncols = 5000", "env.cols");
}

#[test]
fn more_entities_than_cells_is_rejected() {
    let (k, msg) = rejected("kind = \"pred_prey\"\nrows = 4\ncols = 4\nn_agents = 9\nn_prey = 8");
    assert_eq!(k, "env.n_agents + env.n_prey");
    assert!(msg.contains("16"), "{msg}");
    // Exactly full is fine.
    let ok = "[env]\nkind = \"pred_prey\"\nrows = 4\ncols = 4\nn_agents = 8\nn_prey = 8\n";
    assert!(EnvConfig::from_toml_str(ok, "ok").is_ok());
}

#[test]
fn non_finite_or_wrongly_signed_rewards_are_rejected() {
    assert_rejected(
        "kind = \"pred_prey\"\ncapture_reward = inf",
        "env.capture_reward",
    );
    assert_rejected("kind = \"pred_prey\"\ntime_reward = nan", "env.time_reward");
    assert_rejected(
        "kind = \"pred_prey\"\ncollision_reward = -inf",
        "env.collision_reward",
    );
    assert_rejected(
        "kind = \"pred_prey\"\nmis_capture_punishment = 2.0",
        "env.mis_capture_punishment",
    );
}

#[test]
fn zero_episode_limit_and_huge_windows_are_rejected() {
    assert_rejected(
        "kind = \"pred_prey\"\nepisode_limit = 0",
        "env.episode_limit",
    );
    assert_rejected(
        "kind = \"pred_prey\"\nobs_half_width = 1000",
        "env.obs_half_width",
    );
}

#[test]
fn bad_payoffs_are_rejected_naming_the_entry() {
    assert_rejected("kind = \"matrix\"\npayoff = [[1, 2], [3]]", "env.payoff[1]");
    assert_rejected("kind = \"matrix\"\npayoff = [[1, 2], 3]", "env.payoff[1]");
    assert_rejected(
        "kind = \"matrix\"\npayoff = [[1, [2]], [3, 4]]",
        "env.payoff[0][1]",
    );
    assert_rejected(
        "kind = \"matrix\"\npayoff = [[1, nan], [3, 4]]",
        "env.payoff[0][1]",
    );
    assert_rejected("kind = \"matrix\"\npayoff = []", "env.payoff");
    assert_rejected("kind = \"matrix\"\npayoff = 3", "env.payoff");
    // Regular, but agents have different numbers of actions.
    assert_rejected(
        "kind = \"matrix\"\npayoff = [[1, 2, 3], [4, 5, 6]]",
        "env.payoff",
    );
    // Regular, but not the declared number of agents or actions.
    assert_rejected(
        "kind = \"matrix\"\nn_agents = 3\npayoff = [[1, 2], [3, 4]]",
        "env.payoff",
    );
    assert_rejected(
        "kind = \"matrix\"\nn_actions = 3\npayoff = [[1, 2], [3, 4]]",
        "env.payoff",
    );
    assert_rejected(
        "kind = \"matrix\"\nn_agents = 0\npayoff = [[1, 2], [3, 4]]",
        "env.n_agents",
    );
    assert_rejected(
        "kind = \"matrix\"\npayoff = [[1]]\nobs_dim = 0",
        "env.obs_dim",
    );
    assert_rejected("kind = \"matrix\"\npayoff = [[1, \"x\"]]", "env.payoff");
}

#[test]
fn unknown_keys_kinds_and_wrong_types_are_rejected_by_name() {
    let (k, msg) = rejected("kind = \"pred_prey\"\nn_pery = 3");
    assert_eq!(k, "env");
    assert!(msg.contains("n_pery"), "{msg}");
    assert_rejected("kind = \"pred_prey\"\nn_prey = \"eight\"", "env.n_prey");
    assert_rejected("kind = \"pred_prey\"\nrows = -1", "env.rows");
    assert_rejected("kind = \"stag_hunt\"", "env.kind");
    assert_rejected("n_prey = 3", "env.kind");
    assert_rejected("kind = \"matrix\"\npayoff = [[1]]\nextra = 1", "env");
    // Keys outside the [env] table are unknown too.
    let err = EnvConfig::from_toml_str("kind = \"matrix\"\n", "t").unwrap_err();
    assert!(err.to_string().contains("kind"), "{err}");
    let err = EnvConfig::from_toml_str("[env\n", "broken.toml").unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }));
    assert!(err.to_string().starts_with("broken.toml"), "{err}");
}

#[test]
fn omitted_pred_prey_keys_take_the_paper_defaults() {
    let cfg = EnvConfig::from_toml_str(
        "[env]\nkind = \"pred_prey\"\nmis_capture_punishment = -0.5\n",
        "t",
    )
    .unwrap();
    let EnvConfig::PredPrey(c) = cfg else {
        panic!("wrong kind")
    };
    assert_eq!(
        c,
        PredPreyConfig {
            mis_capture_punishment: -0.5,
            ..PredPreyConfig::default()
        }
    );
}

#[test]
fn every_preset_parses_builds_and_round_trips() {
    for &name in PRESET_NAMES {
        let cfg = preset(name).unwrap();
        assert!(preset_toml(name).is_some());
        let text = cfg.to_toml_string();
        assert_eq!(EnvConfig::from_toml_str(&text, name).unwrap(), cfg);
        let env = cfg.build().unwrap();
        assert!(env.n_agents() >= 1);
    }
    assert!(preset("nope").is_none());
    let pp = preset("pred-prey").unwrap().build().unwrap();
    assert_eq!(
        (
            pp.n_agents(),
            pp.n_actions(),
            pp.obs_dim(),
            pp.state_dim(),
            pp.episode_limit()
        ),
        (8, 6, 75, 300, 200)
    );
    assert_eq!(
        preset("pred-prey").unwrap(),
        EnvConfig::PredPrey(PredPreyConfig::default())
    );
}

#[test]
fn resolve_takes_a_preset_or_a_file_and_names_unknown_envs() {
    assert_eq!(
        EnvConfig::resolve("matrix-qtran").unwrap(),
        preset("matrix-qtran").unwrap()
    );
    let dir = std::env::temp_dir().join(format!("ovi-envs-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("game.toml");
    std::fs::write(
        &file,
        "[env]\nkind = \"matrix\"\npayoff = [[1, 0], [0, 1]]\n",
    )
    .unwrap();
    let cfg = EnvConfig::resolve(file.to_str().unwrap()).unwrap();
    assert_eq!(cfg.kind(), "matrix");
    std::fs::write(&file, "[env]\nkind = \"pred_prey\"\nepisode_limit = 0\n").unwrap();
    let err = EnvConfig::resolve(file.to_str().unwrap()).unwrap_err();
    assert_eq!(err.key(), Some("env.episode_limit"));
    std::fs::remove_dir_all(&dir).unwrap();
    let err = EnvConfig::resolve("no-such-env").unwrap_err();
    assert!(matches!(err, ConfigError::UnknownEnv { .. }));
    assert!(err.to_string().contains("pred-prey"), "{err}");
}

#[test]
fn a_learner_config_can_embed_the_env_table() {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Learner {
        lr: f64,
        env: EnvConfig,
    }
    let text = "lr = 0.0005\n[env]\nkind = \"pred_prey\"\nn_prey = 4\n";
    let l: Learner = toml::from_str(text).unwrap();
    assert!(matches!(
        l.env,
        EnvConfig::PredPrey(PredPreyConfig { n_prey: 4, .. })
    ));
    let bad = "lr = 0.0005\n[env]\nkind = \"pred_prey\"\nn_prey = \"four\"\n";
    let err = toml::from_str::<Learner>(bad).err().unwrap().to_string();
    assert!(err.contains("env.n_prey"), "{err}");
}
