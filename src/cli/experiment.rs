//! `cfm experiment fig3 --data DIR ...`: the paper's Fig. 3 sweep (see [`cfm::experiments::fig3`]).

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use cfm::experiments::fig3::{self, Fig3Options, LandmarkSampling, Method, PrepareOptions};
use cfm::fmap::coupled::CfmOptimizer;
use cfm::fmap::optim::OptimOptions;
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct ExperimentArgs {
    #[command(subcommand)]
    which: Which,
}

#[derive(Debug, clap::Subcommand)]
enum Which {
    /// Fig. 3: AUC of FM / FMN / CFM against k with q Gaussian blobs (JSON + Markdown).
    Fig3(Fig3Args),
    /// Figs. 3, 5–7 and the default pipeline as reference: a report folder with report.json,
    /// SVG plots and index.md.
    Report(super::report::ReportArgs),
}

#[derive(Debug, clap::Args)]
pub struct Fig3Args {
    /// Data folder with pairs.tsv (the shared development data).
    #[arg(long, env = "CFM_DATA_DIR")]
    data: PathBuf,
    /// Pairs: pair_ids of pairs.tsv or the aliases faust, wolf, horse, faust5k, catlion.
    #[arg(long, value_delimiter = ',', default_value = "faust,wolf")]
    pairs: Vec<String>,
    /// Basis sizes.
    #[arg(long, value_delimiter = ',', default_value = "40,80,120,200")]
    k: Vec<usize>,
    /// Blob widths σ_b on unit-area shapes.
    #[arg(long, value_delimiter = ',', default_value = "0.05")]
    sigma: Vec<f64>,
    /// Methods: fm, fm-funnel, fmn, cfm-ls, cfm, cfm-exact, cfm-cont, fm+icp, cfm+icp,
    /// fm+bicp, cfm+bicp.
    #[arg(long, value_delimiter = ',', default_value = "fm,fmn,cfm-ls,cfm")]
    methods: Vec<String>,
    /// Number of landmarks (blobs) q.
    #[arg(long, default_value_t = 50)]
    landmarks: usize,
    /// Landmark sampling on the source: euclidean (the docs/MATH.md §5.5 prototype) or geodesic.
    #[arg(long, value_enum, default_value = "euclidean")]
    sampling: SamplingArg,
    /// Seed of the target's vertex permutation.
    #[arg(long, default_value_t = 20161025)]
    seed: u64,
    /// CFM optimiser.
    #[arg(long, value_enum, default_value = "lbfgs")]
    cfm_optimizer: OptimizerArg,
    /// CFM iteration budget (per stage). 300 was chosen by measuring AUC against 100–2000
    /// iterations (bench/FIG3.md: changes ≤ 0.013 AUC); the §5.5 prototype used 2000.
    #[arg(long, default_value_t = 300)]
    cfm_max_iter: usize,
    /// CFM coupling weight μ1.
    #[arg(long, default_value_t = 10.0)]
    mu1: f64,
    /// CFM funnel weight μ2.
    #[arg(long, default_value_t = 1e-2)]
    mu2: f64,
    /// Output folder: writes fig3.json and fig3.md there (else the JSON goes to stdout).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Threads (0 = all cores).
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SamplingArg {
    Euclidean,
    Geodesic,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum OptimizerArg {
    Lbfgs,
    Ncg,
}

pub fn run(a: ExperimentArgs) -> Result<(), String> {
    match a.which {
        Which::Fig3(f) => run_fig3(f),
        Which::Report(r) => super::report::run(r),
    }
}

fn run_fig3(a: Fig3Args) -> Result<(), String> {
    let t0 = Instant::now();
    super::parallelism(a.threads);
    let methods: Vec<Method> = a
        .methods
        .iter()
        .map(|m| {
            Method::parse(m.trim()).ok_or_else(|| {
                let known: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                format!("unknown method {m:?}; known: {}", known.join(", "))
            })
        })
        .collect::<Result<_, _>>()?;
    let mut cfm = match a.cfm_optimizer {
        OptimizerArg::Lbfgs => Fig3Options::default_cfm(a.cfm_max_iter),
        OptimizerArg::Ncg => {
            let mut c = cfm::fmap::coupled::CfmOptions {
                optimizer: CfmOptimizer::Ncg,
                optim: OptimOptions::default(),
                ..Default::default()
            };
            c.optim.max_iter = a.cfm_max_iter;
            c
        }
    };
    cfm.mu1 = a.mu1;
    cfm.mu2 = a.mu2;
    let opts = Fig3Options {
        k_values: a.k.clone(),
        sigmas: a.sigma.clone(),
        methods,
        cfm,
        ..Default::default()
    };
    let specs = fig3::resolve_pairs(&a.data, &a.pairs).map_err(|e| e.to_string())?;
    let popts = PrepareOptions {
        k_max: a.k.iter().copied().max().unwrap_or(0),
        n_landmarks: a.landmarks,
        sampling: match a.sampling {
            SamplingArg::Euclidean => LandmarkSampling::Euclidean,
            SamplingArg::Geodesic => LandmarkSampling::Geodesic,
        },
    };
    let mut reports = Vec::new();
    for spec in &specs {
        super::progress::line(&format!("{}: preparing", spec.id));
        let pair = fig3::load_pair(spec, a.seed, &popts).map_err(|e| e.to_string())?;
        super::progress::line(&format!("{}: prepared in {:.1} s", spec.id, pair.seconds));
        let rep = fig3::run_fig3(&pair, &opts, &mut |line| super::progress::line(line))
            .map_err(|e| e.to_string())?;
        super::progress::line(&format!("{}: evaluated in {:.1} s", spec.id, rep.seconds_eval));
        reports.push(rep);
    }
    let command: Vec<String> = std::env::args().collect();
    let out = json!({
        "experiment": "fig3",
        "command": command.join(" "),
        "settings": {
            "k": a.k, "sigma": a.sigma, "landmarks": a.landmarks, "sampling": popts.sampling,
            "permutation_seed": a.seed, "cfm_optimizer": format!("{:?}", a.cfm_optimizer),
            "cfm_max_iter": a.cfm_max_iter, "mu1": a.mu1, "mu2": a.mu2, "eps": opts.cfm.eps,
            "auc": "mean of the cumulative curve on 101 thresholds in [0, 0.25] (geodesic / sqrt(area_X))",
        },
        "seconds_total": t0.elapsed().as_secs_f64(),
        "pairs": reports,
    });
    let md = fig3::markdown(&reports);
    let text = serde_json::to_string(&out).map_err(|e| e.to_string())?;
    match &a.out {
        Some(dir) => {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let write = |name: &str, body: &str| {
                let p = dir.join(name);
                std::fs::write(&p, body).map_err(|e| format!("{}: {e}", p.display()))
            };
            write("fig3.json", &text)?;
            write("fig3.md", &md)?;
            print!("{md}");
        }
        None => {
            let mut so = std::io::stdout().lock();
            writeln!(so, "{text}").map_err(|e| e.to_string())?;
            eprint!("{md}");
        }
    }
    Ok(())
}
