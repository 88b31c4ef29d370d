//! Built-in environment presets, compiled in from `crates/envs/presets/*.toml`.
//!
//! | name | environment |
//! |---|---|
//! | `matrix-ovi` | the paper's matrix game (Table 1a) |
//! | `matrix-qtran` | the QTRAN / WQMIX non-monotonic matrix game |
//! | `pred-prey` | predator–prey with mis-capture punishment −2, 8 predators, 8 prey |

use crate::config::EnvConfig;

/// The preset names, in the order they are listed.
pub const PRESET_NAMES: &[&str] = &["matrix-ovi", "matrix-qtran", "pred-prey"];

/// The TOML text of a preset (an `[env]` table), for printing and editing.
#[must_use]
pub fn preset_toml(name: &str) -> Option<&'static str> {
    Some(match name {
        "matrix-ovi" => include_str!("../presets/matrix-ovi.toml"),
        "matrix-qtran" => include_str!("../presets/matrix-qtran.toml"),
        "pred-prey" => include_str!("../presets/pred-prey.toml"),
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
