//! `ovi presets`: list the built-in presets, or print one for editing.

use crate::CliError;

/// Arguments of `ovi presets`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// `show NAME` prints the preset's TOML.
    #[command(subcommand)]
    pub action: Option<Action>,
}

/// What to do with the presets.
#[derive(Debug, clap::Subcommand)]
pub enum Action {
    /// Print one preset as TOML (edit it and pass it with `ovi train --config`).
    Show {
        /// The preset, e.g. `pred-prey/qmix-ovi`.
        name: String,
    },
}

/// Runs `ovi presets`.
pub fn run(args: Args) -> Result<(), CliError> {
    match args.action {
        None => {
            for name in ovi_algo::presets::names() {
                println!("{name}");
            }
            Ok(())
        }
        Some(Action::Show { name }) => {
            print!(
                "{}",
                ovi_algo::presets::show(&name).map_err(CliError::input)?
            );
            Ok(())
        }
    }
}
