//! One module per subcommand.

pub mod aggregate;
pub mod bench_train;
pub mod emit;
pub mod eval;
pub mod grads;
pub mod inspect;
pub mod ledger;
pub mod ledger_table;
pub mod pipeline;
pub mod plot_cmd;
pub mod presets;
pub mod render;
pub mod reproduce;
pub mod rollout;
pub mod sweep;
pub mod train;
