//! `truthcart`: the one user-facing binary. Each subcommand group lives in `commands/`.

mod commands;
mod marker_range;
mod truth;

use clap::Parser;

fn main() -> std::process::ExitCode {
    commands::init_logging();
    let args = commands::Cli::parse();
    match commands::run(args) {
        Ok(code) => code,
        // `truthcart lidar dump | head`: a closed pipe is the reader's choice, not an error.
        Err(err) if is_broken_pipe(&err) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            // One line on stderr (under systemd that is the journal): the whole chain.
            eprintln!("error: {}", error_chain(&err));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line, `a: b: c`. The library errors put their source's
/// text in their own message already (so they read whole when printed alone); a cause whose
/// text the line already ends with is not repeated.
fn error_chain(err: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if line.ends_with(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|cause| {
        cause
            .downcast_ref::<std::io::Error>()
            .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot open capture x.pcap: {source}")]
    struct Open {
        source: std::io::Error,
    }

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let err = anyhow::Error::new(Open { source: io }).context("lidar info");
        assert_eq!(
            error_chain(&err),
            "lidar info: cannot open capture x.pcap: no such file"
        );
    }

    #[test]
    fn a_bad_config_reads_one_problem_a_line_after_the_context() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.toml");
        std::fs::write(
            &path,
            "[lidar]\nport = 2368\nexpected_rmp = 600\nexpected_rpm = 5\n",
        )
        .unwrap();
        let err = crate::commands::load_config(&path)
            .unwrap_err()
            .context("the demo's cart config");
        let text = error_chain(&err);
        let lines: Vec<&str> = text.lines().collect();
        let file = path.display().to_string();
        assert_eq!(lines.len(), 2, "{text}");
        assert!(
            lines[0].starts_with(&format!("the demo's cart config: {file}:3")),
            "{text}"
        );
        assert!(lines[0].contains("expected_rmp"), "{text}");
        assert!(lines[1].starts_with(&format!("{file}:4")), "{text}");
        assert!(lines[1].contains("expected_rpm"), "{text}");
    }
}
