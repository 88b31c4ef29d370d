//! Built-in environment presets, compiled in from `crates/envs/presets/*.toml`.
//!
//! | name | environment |
//! |---|---|
//! | `matrix-ovi` | the paper's matrix game (Table 1a) |
//! | `matrix-qtran` | the QTRAN / WQMIX non-monotonic matrix game |
//! | `pred-prey` | predator–prey with mis-capture punishment −2, 8 predators, 8 prey |
//! | `smaclite-3m` | SMAC-lite 3m: 3 marines vs 3 marines |
//! | `smaclite-8m` | SMAC-lite 8m: 8 marines vs 8 marines |
//! | `smaclite-2s3z` | SMAC-lite 2s3z: 2 stalkers + 3 zealots on each side |
//! | `smaclite-3s5z` | SMAC-lite 3s5z: 3 stalkers + 5 zealots on each side |
//! | `smaclite-5m_vs_6m` | SMAC-lite 5m_vs_6m: 5 marines vs 6 marines |
//! | `smaclite-8m_vs_9m` | SMAC-lite 8m_vs_9m: 8 marines vs 9 marines |
//! | `smaclite-10m_vs_11m` | SMAC-lite 10m_vs_11m: 10 marines vs 11 marines |
//! | `smaclite-3s_vs_4z` | SMAC-lite 3s_vs_4z: 3 stalkers vs 4 zealots |
//! | `smaclite-3s_vs_5z` | SMAC-lite 3s_vs_5z: 3 stalkers vs 5 zealots |

use crate::config::EnvConfig;

/// The preset names, in the order they are listed.
pub const PRESET_NAMES: &[&str] = &[
    "matrix-ovi",
    "matrix-qtran",
    "pred-prey",
    "smaclite-3m",
    "smaclite-8m",
    "smaclite-2s3z",
    "smaclite-3s5z",
    "smaclite-5m_vs_6m",
    "smaclite-8m_vs_9m",
    "smaclite-10m_vs_11m",
    "smaclite-3s_vs_4z",
    "smaclite-3s_vs_5z",
];

/// The TOML text of a preset (an `[env]` table), for printing and editing.
#[must_use]
pub fn preset_toml(name: &str) -> Option<&'static str> {
    Some(match name {
        "matrix-ovi" => include_str!("../presets/matrix-ovi.toml"),
        "matrix-qtran" => include_str!("../presets/matrix-qtran.toml"),
        "pred-prey" => include_str!("../presets/pred-prey.toml"),
        "smaclite-3m" => include_str!("../presets/smaclite-3m.toml"),
        "smaclite-8m" => include_str!("../presets/smaclite-8m.toml"),
        "smaclite-2s3z" => include_str!("../presets/smaclite-2s3z.toml"),
        "smaclite-3s5z" => include_str!("../presets/smaclite-3s5z.toml"),
        "smaclite-5m_vs_6m" => include_str!("../presets/smaclite-5m_vs_6m.toml"),
        "smaclite-8m_vs_9m" => include_str!("../presets/smaclite-8m_vs_9m.toml"),
        "smaclite-10m_vs_11m" => include_str!("../presets/smaclite-10m_vs_11m.toml"),
        "smaclite-3s_vs_4z" => include_str!("../presets/smaclite-3s_vs_4z.toml"),
        "smaclite-3s_vs_5z" => include_str!("../presets/smaclite-3s_vs_5z.toml"),
        _ => return None,
    })
}

/// The validated config of a preset, or `None` for an unknown name.
#[must_use]
pub fn preset(name: &str) -> Option<EnvConfig> {
    let text = preset_toml(name)?;
    Some(
        EnvConfig::from_toml_str(text, name)
            .unwrap_or_else(|e| panic!("built-in preset `{name}` is invalid: {e}")),
    )
}
