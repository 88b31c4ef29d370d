//! One module per subcommand.

pub mod eval;
pub mod grads;
pub mod plot_cmd;
pub mod presets;
pub mod render;
pub mod reproduce;
pub mod rollout;
pub mod train;
