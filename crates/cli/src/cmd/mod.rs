//! One module per subcommand.

pub mod grads;
pub mod rollout;
