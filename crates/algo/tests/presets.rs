//! Every built-in preset parses, validates and builds its environment and learner.

use ovi_algo::{presets, run::AnyLearner};

#[test]
fn every_built_in_preset_is_a_valid_config_that_builds() {
    let names: Vec<String> = presets::names().collect();
    assert!(names.len() > 80, "only {} presets", names.len());
    for name in &names {
        let cfg = presets::config(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        let env = cfg.env.build().unwrap_or_else(|e| panic!("{name}: {e}"));
        let _ = AnyLearner::new(&cfg.learner, env.spec(), 0);
        assert!(presets::show(name).unwrap().contains("[learner]"), "{name}");
    }
}

#[test]
fn unknown_presets_are_refused_by_name() {
    for bad in [
        "matrix-ovi/nope",
        "nope/qmix",
        "smaclite-9z/qmix",
        "smaclite-3m/nope",
        "",
    ] {
        let e = presets::config(bad).unwrap_err().to_string();
        assert!(e.contains(&format!("`{bad}`")), "{e}");
    }
}
