//! Built-in presets `ENV/ALGO` (the paper's settings), compiled in from `crates/algo/presets/`.
//!
//! Each environment has a base file `presets/ENV.toml` (the `[env]` table, the `[run]`
//! length and the learner settings that depend on the task) and each algorithm a small file
//! `presets/ENV/ALGO.toml` with what is particular to it; a preset is the base with the
//! algorithm file merged on top. `ovi presets show NAME` prints the merged result.

use crate::config::Config;
use crate::error::ConfigError;
use crate::overrides::merge;

/// `(environment, base TOML)`.
const BASES: &[(&str, &str)] = &[
    ("matrix-ovi", include_str!("../presets/matrix-ovi.toml")),
    ("pred-prey", include_str!("../presets/pred-prey.toml")),
    ("smaclite", include_str!("../presets/smaclite.toml")),
];

/// SMAC-lite maps with a preset per algorithm (`smaclite-MAP/ALGO`).
pub const SMACLITE_MAPS: [&str; 9] = [
    "3m",
    "8m",
    "2s3z",
    "3s5z",
    "5m_vs_6m",
    "3s_vs_4z",
    "3s_vs_5z",
    "8m_vs_9m",
    "10m_vs_11m",
];

/// `(ALGO, algorithm TOML)` of the SMAC-lite presets (shared by every map).
const SMACLITE_ALGOS: &[(&str, &str)] = &[
    ("vdn", include_str!("../presets/smaclite/vdn.toml")),
    ("qmix", include_str!("../presets/smaclite/qmix.toml")),
    ("qplex", include_str!("../presets/smaclite/qplex.toml")),
    ("cw-qmix", include_str!("../presets/smaclite/cw-qmix.toml")),
    ("ow-qmix", include_str!("../presets/smaclite/ow-qmix.toml")),
    ("qtran", include_str!("../presets/smaclite/qtran.toml")),
    (
        "qmix-ovi",
        include_str!("../presets/smaclite/qmix-ovi.toml"),
    ),
    (
        "qplex-ovi",
        include_str!("../presets/smaclite/qplex-ovi.toml"),
    ),
    ("maven", include_str!("../presets/smaclite/maven.toml")),
    (
        "maven-hier",
        include_str!("../presets/smaclite/maven-hier.toml"),
    ),
];

/// `(ENV/ALGO, algorithm TOML)`.
const ALGOS: &[(&str, &str)] = &[
    (
        "matrix-ovi/vdn",
        include_str!("../presets/matrix-ovi/vdn.toml"),
    ),
    (
        "matrix-ovi/qmix",
        include_str!("../presets/matrix-ovi/qmix.toml"),
    ),
    (
        "matrix-ovi/qplex",
        include_str!("../presets/matrix-ovi/qplex.toml"),
    ),
    (
        "matrix-ovi/cw-qmix",
        include_str!("../presets/matrix-ovi/cw-qmix.toml"),
    ),
    (
        "matrix-ovi/ow-qmix",
        include_str!("../presets/matrix-ovi/ow-qmix.toml"),
    ),
    (
        "matrix-ovi/qtran",
        include_str!("../presets/matrix-ovi/qtran.toml"),
    ),
    (
        "matrix-ovi/qmix-ovi",
        include_str!("../presets/matrix-ovi/qmix-ovi.toml"),
    ),
    (
        "matrix-ovi/qplex-ovi",
        include_str!("../presets/matrix-ovi/qplex-ovi.toml"),
    ),
    (
        "matrix-ovi/tabular-ovi",
        include_str!("../presets/matrix-ovi/tabular-ovi.toml"),
    ),
    (
        "matrix-ovi/maven",
        include_str!("../presets/matrix-ovi/maven.toml"),
    ),
    (
        "matrix-ovi/maven-hier",
        include_str!("../presets/matrix-ovi/maven-hier.toml"),
    ),
    (
        "pred-prey/vdn",
        include_str!("../presets/pred-prey/vdn.toml"),
    ),
    (
        "pred-prey/qmix",
        include_str!("../presets/pred-prey/qmix.toml"),
    ),
    (
        "pred-prey/qplex",
        include_str!("../presets/pred-prey/qplex.toml"),
    ),
    (
        "pred-prey/cw-qmix",
        include_str!("../presets/pred-prey/cw-qmix.toml"),
    ),
    (
        "pred-prey/ow-qmix",
        include_str!("../presets/pred-prey/ow-qmix.toml"),
    ),
    (
        "pred-prey/qtran",
        include_str!("../presets/pred-prey/qtran.toml"),
    ),
    (
        "pred-prey/qmix-ovi",
        include_str!("../presets/pred-prey/qmix-ovi.toml"),
    ),
    (
        "pred-prey/qplex-ovi",
        include_str!("../presets/pred-prey/qplex-ovi.toml"),
    ),
    (
        "pred-prey/maven",
        include_str!("../presets/pred-prey/maven.toml"),
    ),
    (
        "pred-prey/maven-hier",
        include_str!("../presets/pred-prey/maven-hier.toml"),
    ),
];

/// Every preset name, in order.
pub fn names() -> impl Iterator<Item = String> {
    ALGOS
        .iter()
        .map(|(n, _)| n.to_string())
        .chain(SMACLITE_MAPS.iter().flat_map(|m| {
            SMACLITE_ALGOS
                .iter()
                .map(move |(a, _)| format!("smaclite-{m}/{a}"))
        }))
}

/// The merged TOML table of a preset.
pub fn table(name: &str) -> Result<toml::Table, ConfigError> {
    if let Some(rest) = name.strip_prefix("smaclite-") {
        return smaclite_table(name, rest);
    }
    let (_, algo) = ALGOS
        .iter()
        .find(|(n, _)| *n == name)
        .ok_or_else(|| ConfigError::UnknownPreset(name.to_string()))?;
    let env = name.split('/').next().expect("ENV/ALGO");
    let (_, base) = BASES
        .iter()
        .find(|(n, _)| *n == env)
        .expect("every preset has a base");
    let mut table: toml::Table = base.parse().expect("built-in presets parse");
    let over: toml::Table = algo.parse().expect("built-in presets parse");
    merge(&mut table, over);
    Ok(table)
}

fn smaclite_table(name: &str, rest: &str) -> Result<toml::Table, ConfigError> {
    let unknown = || ConfigError::UnknownPreset(name.to_string());
    let (map, algo) = rest.split_once('/').ok_or_else(unknown)?;
    if !SMACLITE_MAPS.contains(&map) {
        return Err(unknown());
    }
    let (_, algo_toml) = SMACLITE_ALGOS
        .iter()
        .find(|(a, _)| *a == algo)
        .ok_or_else(unknown)?;
    let (_, base) = BASES
        .iter()
        .find(|(n, _)| *n == "smaclite")
        .expect("smaclite base");
    let mut table: toml::Table = base.parse().expect("built-in presets parse");
    if let Some(toml::Value::Table(env)) = table.get_mut("env") {
        env.insert("map".into(), toml::Value::String(map.to_string()));
    }
    merge(
        &mut table,
        algo_toml.parse().expect("built-in presets parse"),
    );
    Ok(table)
}

/// A preset as a validated config.
pub fn config(name: &str) -> Result<Config, ConfigError> {
    Config::from_table(table(name)?)
}

/// A preset as TOML text, for editing (`ovi presets show NAME`).
pub fn show(name: &str) -> Result<String, ConfigError> {
    Ok(format!(
        "# preset {name}: edit and pass with `ovi train --config FILE`\n{}",
        toml::to_string(&table(name)?).expect("tables serialise")
    ))
}
