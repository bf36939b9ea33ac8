//! `truthcart solve FILE`: optimize a graph file (batch Levenberg-Marquardt, or the incremental
//! smoother replaying the file in time order) and report the error before and after.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::ValueEnum;
use fusion::smoother::io::{self, Format};
use fusion::smoother::{levenberg_marquardt, Isam, IsamParams, LmParams};
use serde::Serialize;

/// Graph file format on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// g2o by extension, otherwise by the tags present.
    Auto,
    G2o,
    Gtsam,
    Truthcart,
}

/// `truthcart solve ...`
#[derive(Debug, clap::Args)]
pub struct SolveArgs {
    /// The graph file.
    file: PathBuf,
    /// Format of the graph file.
    #[arg(long, value_enum, default_value_t = FormatArg::Auto)]
    format: FormatArg,
    /// Replay the file through the incremental smoother, one pose per update, instead of
    /// batch Levenberg-Marquardt; the reported error is the smoother's last estimate.
    #[arg(long)]
    incremental: bool,
    /// Write the solution (truthcart's graph format, the file's factors with solved vertices).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object instead of the text summary.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct Summary {
    initial_error: f64,
    final_error: f64,
    iterations: usize,
    time_s: f64,
    poses: usize,
    landmarks: usize,
}

pub fn run(args: SolveArgs) -> anyhow::Result<ExitCode> {
    let text = std::fs::read_to_string(&args.file)
        .with_context(|| format!("reading {}", args.file.display()))?;
    let format = match args.format {
        FormatArg::Auto => io::detect(&args.file, &text),
        FormatArg::G2o => Format::G2o,
        FormatArg::Gtsam => Format::Gtsam,
        FormatArg::Truthcart => Format::Truthcart,
    };
    let mut graph = io::parse(&text, format, &args.file)?;
    let file_factors = graph.factors.clone();
    let anchored = graph.anchor_gauge();
    if let Some(k) = anchored {
        log::debug!(
            "no prior in {}: gauge fixed at {k}'s initial value",
            args.file.display()
        );
    }
    let initial_error = graph.error(&graph.initial);
    let start = Instant::now();
    let (values, final_error, iterations) = if args.incremental {
        let mut isam = Isam::new(IsamParams::default());
        let steps = graph.incremental_steps();
        let n = steps.len();
        for mut step in steps {
            isam.predict(&mut step);
            isam.update(step.factors, step.values)?;
        }
        log::info!("{:?}", isam.stats());
        (isam.estimate(), isam.error(), n)
    } else {
        let r = levenberg_marquardt(&graph, &graph.initial, &LmParams::default())?;
        (r.values, r.final_error, r.iterations)
    };
    let time_s = start.elapsed().as_secs_f64();
    let summary = Summary {
        initial_error,
        final_error,
        iterations,
        time_s,
        poses: values.num_poses(),
        landmarks: values.num_landmarks(),
    };
    if let Some(path) = &args.out {
        let f = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut w = BufWriter::new(f);
        io::truthcart::write(&mut w, &file_factors, &values)
            .and_then(|_| w.flush())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!("file           {} ({format})", args.file.display());
        println!(
            "variables      {} poses, {} landmarks",
            summary.poses, summary.landmarks
        );
        println!("factors        {}", file_factors.len());
        if let Some(k) = anchored {
            println!("gauge          no prior in the file: fixed at {k}'s initial value");
        }
        println!(
            "solver         {}",
            if args.incremental {
                "incremental (one pose per update)"
            } else {
                "batch Levenberg-Marquardt"
            }
        );
        println!("initial error  {initial_error:.6}");
        println!("final error    {final_error:.6}  (0.5 * sum of squared whitened residuals)");
        println!(
            "{}     {iterations}",
            if args.incremental {
                "updates   "
            } else {
                "iterations"
            }
        );
        println!("time           {time_s:.4} s");
    }
    Ok(ExitCode::SUCCESS)
}
