//! `truthcart config`: print the default configuration, validate a file.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;

/// `truthcart config ...`
#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Print a complete, commented configuration: every key with its default and meaning.
    Default,
    /// Validate a configuration file (and the files it references); exit 0 if valid, 1 if not.
    Check {
        /// The TOML file to check.
        file: PathBuf,
    },
}

pub fn run(cmd: ConfigCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        ConfigCommand::Default => {
            print!("{}", ::config::Config::default_toml());
            Ok(ExitCode::SUCCESS)
        }
        ConfigCommand::Check { file } => match ::config::Config::load(&file) {
            Ok(_) => {
                println!("{}: valid", file.display());
                Ok(ExitCode::SUCCESS)
            }
            Err(errors) => {
                // One error per line, `file:line: key ...`, so editors can jump to them.
                eprintln!("{errors}");
                Ok(ExitCode::FAILURE)
            }
        },
    }
}
