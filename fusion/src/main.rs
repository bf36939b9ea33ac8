//! `truthcart`: the one user-facing binary. Each subcommand group lives in `cli/`.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    cli::init_logging();
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(code) => code,
        Err(err) => {
            // `{:#}` prints the whole context chain on one line: journald-friendly.
            log::error!("{err:#}");
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
