//! Incremental smoother benchmark: replays a graph file one pose per update, as the cart would
//! (new variables predicted from the current estimate), timing each update together with the
//! latest pose's estimate; then the end-of-run batch Levenberg-Marquardt from that estimate.
//!
//!     cargo run --release -p fusion --example bench_smoother -- FILE [g2o|gtsam|truthcart]
//!
//! Prints `RESULT name value` lines (times in seconds, errors as 0.5 * chi2).

use std::path::PathBuf;
use std::time::Instant;

use fusion::smoother::io::{self, Format};
use fusion::smoother::{levenberg_marquardt, Isam, IsamParams, LmParams};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let path = PathBuf::from(
        args.next()
            .ok_or_else(|| anyhow::anyhow!("usage: bench_smoother FILE [FORMAT]"))?,
    );
    let text = std::fs::read_to_string(&path)?;
    let format = match args.next().as_deref() {
        Some("g2o") => Format::G2o,
        Some("gtsam") => Format::Gtsam,
        Some("truthcart") => Format::Truthcart,
        Some(other) => anyhow::bail!("unknown format {other}"),
        None => io::detect(&path, &text),
    };
    let mut graph = io::parse(&text, format, &path)?;
    graph.anchor_gauge();
    let steps = graph.incremental_steps();
    let mut isam = Isam::new(IsamParams::default());
    let mut times = Vec::with_capacity(steps.len());
    let total = Instant::now();
    let mut sink = 0.0;
    for mut step in steps {
        let t = Instant::now();
        isam.predict(&mut step);
        isam.update(step.factors, step.values)?;
        if let Some((_, p)) = isam.latest_pose() {
            sink += p.x;
        }
        times.push(t.elapsed().as_secs_f64());
    }
    let total_s = total.elapsed().as_secs_f64();
    let incremental_error = isam.error();
    let t = Instant::now();
    let batch = levenberg_marquardt(&graph, &isam.estimate(), &LmParams::default())?;
    let batch_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let from_initial = levenberg_marquardt(&graph, &graph.initial, &LmParams::default())?;
    let from_initial_s = t.elapsed().as_secs_f64();
    times.sort_by(f64::total_cmp);
    let pct = |q: f64| times[((times.len() as f64 - 1.0) * q).round() as usize];
    println!(
        "# {} ({format}): {:?}, checksum {sink:.3}",
        path.display(),
        isam.stats()
    );
    println!("RESULT steps {}", times.len());
    println!("RESULT total_s {total_s:.6}");
    println!("RESULT p50_ms {:.6}", pct(0.5) * 1e3);
    println!("RESULT p99_ms {:.6}", pct(0.99) * 1e3);
    println!("RESULT max_ms {:.6}", times[times.len() - 1] * 1e3);
    println!("RESULT incremental_error {incremental_error:.6}");
    println!("RESULT batch_after_error {:.6}", batch.final_error);
    println!("RESULT batch_after_iterations {}", batch.iterations);
    println!("RESULT batch_after_s {batch_s:.6}");
    println!(
        "RESULT batch_from_initial_error {:.6}",
        from_initial.final_error
    );
    println!("RESULT batch_from_initial_s {from_initial_s:.6}");
    Ok(())
}
