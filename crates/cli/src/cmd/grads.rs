//! `ovi grads` (not yet implemented).

use crate::CliError;

/// Arguments of `ovi grads`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `ovi grads`.
pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::input("`ovi grads` is not implemented yet"))
}
