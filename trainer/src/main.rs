//! The `texavatars` command line.

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "texavatars", version, about = "Train and render TexAvatars Gaussian head avatars on Vulkan")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the Vulkan device, run every engine kernel against its CPU reference and print
    /// the GPU profile table.
    Selfcheck,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Selfcheck => texavatars::selfcheck::run(),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            std::process::ExitCode::FAILURE
        }
    }
}
