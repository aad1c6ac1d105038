//! Command-line interface: argument parsing and one module per subcommand.

mod bench;
mod demo;
mod experiment;
mod healthcheck;
mod matching;
mod progress;
mod report;
mod serve;
mod spectrum;
mod view;

use clap::{Parser, Subcommand};

/// Dense correspondences between deformable 3D shapes with (coupled) functional maps.
#[derive(Debug, Parser)]
#[command(name = "cfm", version, about)]
pub struct Cli {
    /// No progress on stderr (`match`, `spectrum`, `experiment`; a spinner is shown only when
    /// stderr is a terminal).
    #[arg(long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// First run without data: matches two generated shapes with a known correspondence,
    /// prints the error and writes the meshes and the truth (default folder `cfm-demo/`).
    Demo(demo::Args),
    /// Laplace–Beltrami eigenbasis of a mesh: prints one JSON object.
    Spectrum(spectrum::Args),
    /// Dense correspondence between two meshes: prints one JSON object.
    Match(matching::MatchArgs),
    /// Geodesic error of a `cfm match` result against a ground truth.
    Eval(matching::EvalArgs),
    /// Reproducible experiments of the paper (`fig3`; `report`: Figs. 3, 5–7 with plots).
    Experiment(experiment::ExperimentArgs),
    /// Benchmarks (`shot`: SHOT descriptor timing on a mesh).
    Bench(bench::BenchArgs),
    /// The correspondence viewer as one HTML file: both meshes, the map's colour transfer and,
    /// with `--truth`, its error heat map and Princeton curve (no server needed).
    View(view::Args),
    /// Probes a running service: exit 0 when `GET URL` answers 200 (the container HEALTHCHECK).
    Healthcheck(healthcheck::Args),
    /// The REST service (see the README's "Service" section).
    Serve(serve::ServeArgs),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> Result<(), String> {
    let q = cli.quiet;
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Spectrum(a) => spectrum::run(a, &progress::start("cfm spectrum", q)),
        Command::Match(a) => matching::run_match(a, &progress::start("cfm match", q)),
        Command::Eval(a) => matching::run_eval(a),
        Command::Experiment(a) => {
            let _spinner = progress::start("cfm experiment", q);
            experiment::run(a)
        }
        Command::Bench(a) => bench::run(a),
        Command::View(a) => view::run(a),
        Command::Healthcheck(a) => healthcheck::run(a),
        Command::Serve(a) => serve::run(a),
    }
}

/// Sets faer's global parallelism and returns the `Par` to pass to kernels.
/// `threads = 0` means all cores.
pub fn parallelism(threads: usize) -> faer::Par {
    let n = if threads == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    } else {
        threads
    };
    let par = if n <= 1 { faer::Par::Seq } else { faer::Par::rayon(n) };
    faer::set_global_parallelism(par);
    par
}
