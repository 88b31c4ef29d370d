//! `ovi rollout` (not yet implemented).

use crate::CliError;

/// Arguments of `ovi rollout`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `ovi rollout`.
pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::input("`ovi rollout` is not implemented yet"))
}
