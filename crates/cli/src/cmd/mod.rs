//! One module per subcommand.

pub mod eval;
pub mod grads;
pub mod presets;
pub mod render;
pub mod rollout;
pub mod train;
