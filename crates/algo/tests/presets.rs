//! Every built-in preset parses, validates and builds its environment and learner.

use ovi_algo::config::{Algo, ZPolicyKind};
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
        // The preset is the learner its name says: the longest algorithm name that
        // begins the part after `/` (`qmix-ovi`, not `qmix`; `maven-hier` is MAVEN).
        let tail = name.rsplit('/').next().unwrap();
        let named = Algo::ALL
            .into_iter()
            .filter(|a| tail.starts_with(a.name()))
            .max_by_key(|a| a.name().len())
            .unwrap_or_else(|| panic!("{name}: no algorithm in the name"));
        assert_eq!(cfg.learner.algo, named, "{name}");
        if tail == "maven-hier" {
            assert_eq!(
                cfg.learner.maven.z_policy,
                ZPolicyKind::Hierarchical,
                "{name}"
            );
        }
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
