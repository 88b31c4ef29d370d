//! The `ovi` binary: a thin shell over [`ovi_cli`].

fn main() {
    std::process::exit(ovi_cli::main_with_args(std::env::args_os()));
}
