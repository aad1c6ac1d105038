//! `cfm experiment report --data DIR --out DIR`: Fig. 3 (blobs, AUC against k), Figs. 5–6
//! (SHOT inputs), Fig. 7 (coverage) and the default pipeline as the practical reference, as a
//! folder with `report.json`, SVG plots and `index.md` (see [`cfm::experiments::shot_figs`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use cfm::experiments::fig3::{
    self, Fig3Options, Fig3PairReport, LandmarkSampling, Method, PrepareOptions,
};
use cfm::experiments::plots;
use cfm::experiments::shot_figs::{self, ShotExperimentOptions, ShotPairReport, ShotSetting};
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// Data folder with pairs.tsv (the shared development data).
    #[arg(long, env = "CFM_DATA_DIR")]
    data: PathBuf,
    /// Output folder (created): report.json, index.md, *.svg.
    #[arg(long)]
    out: PathBuf,
    /// Pairs of the SHOT experiment (Figs. 5–7): ids of pairs.tsv or aliases. Pairs whose id
    /// starts with `faust` use the human setting, the others the animal setting.
    #[arg(long, value_delimiter = ',', default_value = "faust,faust5k,wolf,horse")]
    pairs: Vec<String>,
    /// Pairs of the Fig. 3 sweep (empty string = skip Fig. 3).
    #[arg(long, value_delimiter = ',', default_value = "faust,wolf")]
    fig3_pairs: Vec<String>,
    /// Fig. 3 basis sizes.
    #[arg(long, value_delimiter = ',', default_value = "40,80,120,200")]
    fig3_k: Vec<usize>,
    /// Fig. 3 blob width σ_b (unit-area).
    #[arg(long, default_value_t = 0.05)]
    sigma: f64,
    /// Fig. 3 landmarks (blobs) q.
    #[arg(long, default_value_t = 50)]
    landmarks: usize,
    /// Methods (both experiments).
    #[arg(long, value_delimiter = ',', default_value = "fm,fmn,cfm")]
    methods: Vec<String>,
    /// Human setting: basis size k and SHOT bins nb (q = 32(nb + 1)).
    #[arg(long, default_value_t = 30)]
    human_k: usize,
    /// Human SHOT bins (9 → q = 320).
    #[arg(long, default_value_t = 9)]
    human_bins: usize,
    /// Animal setting basis size k.
    #[arg(long, default_value_t = 100)]
    animal_k: usize,
    /// Animal SHOT bins (10 → q = 352).
    #[arg(long, default_value_t = 10)]
    animal_bins: usize,
    /// Final k of the default-pipeline references.
    #[arg(long, default_value_t = 100)]
    pipeline_k: usize,
    /// Skip the default-pipeline references.
    #[arg(long)]
    no_references: bool,
    /// Seed of the target's vertex permutation.
    #[arg(long, default_value_t = 20161025)]
    seed: u64,
    /// CFM iteration budget (L-BFGS), as `experiment fig3`.
    #[arg(long, default_value_t = 300)]
    cfm_max_iter: usize,
    /// Threads of faer's parallel kernels (0 = all cores; default 1, see `cfm match --help`).
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

fn parse_methods(names: &[String]) -> Result<Vec<Method>, String> {
    names
        .iter()
        .map(|m| {
            Method::parse(m.trim()).ok_or_else(|| {
                let known: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                format!("unknown method {m:?}; known: {}", known.join(", "))
            })
        })
        .collect()
}

/// Versions of a few dependencies, read from the Cargo.lock the binary was built with.
fn crate_versions() -> serde_json::Map<String, serde_json::Value> {
    const LOCK: &str = include_str!("../../Cargo.lock");
    let wanted = ["faer", "kiddo", "plotters", "plotters-svg", "serde_json", "clap"];
    let mut out = serde_json::Map::new();
    let mut name: Option<&str> = None;
    for line in LOCK.lines() {
        if let Some(n) = line.strip_prefix("name = ") {
            name = Some(n.trim_matches('"'));
        } else if let (Some(n), Some(v)) = (name, line.strip_prefix("version = ")) {
            if wanted.contains(&n) && !out.contains_key(n) {
                out.insert(n.to_string(), json!(v.trim_matches('"')));
            }
            name = None;
        }
    }
    out
}

/// The git commit of the source tree the binary was built from, if it is still there.
fn git_commit() -> String {
    let dir = env!("CARGO_MANIFEST_DIR");
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(["-C", dir])
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match run(&["rev-parse", "HEAD"]) {
        Some(c) => {
            let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{c} (with uncommitted changes)") } else { c }
        }
        None => "unknown".into(),
    }
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim().to_string()
}

fn f3(x: f64) -> String {
    if x.is_finite() { format!("{x:.3}") } else { "—".into() }
}

pub fn run(a: ReportArgs) -> Result<(), String> {
    let t0 = Instant::now();
    let load_start = loadavg();
    super::parallelism(a.threads);
    let methods = parse_methods(&a.methods)?;
    let mut solvers = Fig3Options {
        k_values: a.fig3_k.clone(),
        sigmas: vec![a.sigma],
        methods: methods.clone(),
        cfm: Fig3Options::default_cfm(a.cfm_max_iter),
        ..Default::default()
    };
    solvers.cfm.mu1 = 10.0;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;

    // Fig. 3.
    let fig3_names: Vec<String> =
        a.fig3_pairs.iter().map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
    let mut fig3: Vec<Fig3PairReport> = Vec::new();
    if !fig3_names.is_empty() {
        let specs = fig3::resolve_pairs(&a.data, &fig3_names).map_err(|e| e.to_string())?;
        let popts = PrepareOptions {
            k_max: a.fig3_k.iter().copied().max().unwrap_or(0),
            n_landmarks: a.landmarks,
            sampling: LandmarkSampling::Euclidean,
        };
        for spec in &specs {
            super::progress::line(&format!("fig3 {}: preparing", spec.id));
            let pair = fig3::load_pair(spec, a.seed, &popts).map_err(|e| e.to_string())?;
            let rep = fig3::run_fig3(&pair, &solvers, &mut |l| super::progress::line(l))
                .map_err(|e| e.to_string())?;
            fig3.push(rep);
        }
    }
    let seconds_fig3 = t0.elapsed().as_secs_f64();

    // Figs. 5–7 and the references.
    let t1 = Instant::now();
    let names: Vec<String> =
        a.pairs.iter().map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
    let specs = fig3::resolve_pairs(&a.data, &names).map_err(|e| e.to_string())?;
    let mut pipeline = cfm::pipeline::MatchOptions::default();
    pipeline.k = a.pipeline_k;
    pipeline.k_init = pipeline.k_init.min(a.pipeline_k);
    let sopts = ShotExperimentOptions {
        methods: methods.clone(),
        solvers: solvers.clone(),
        references: !a.no_references,
        pipeline,
    };
    let mut shot: Vec<ShotPairReport> = Vec::new();
    for spec in &specs {
        let mut setting = ShotSetting::for_pair(&spec.id);
        if setting.name == "humans" {
            (setting.k, setting.bins) = (a.human_k, a.human_bins);
        } else {
            (setting.k, setting.bins) = (a.animal_k, a.animal_bins);
        }
        let k_max = if sopts.references { setting.k.max(a.pipeline_k) } else { setting.k };
        super::progress::line(&format!(
            "shot {}: preparing ({} setting, k = {})",
            spec.id, setting.name, setting.k
        ));
        let pair = shot_figs::load(spec, a.seed, k_max).map_err(|e| e.to_string())?;
        let rep = shot_figs::run_shot(&pair, &setting, &sopts, &mut |l| super::progress::line(l))
            .map_err(|e| e.to_string())?;
        shot.push(rep);
    }
    let seconds_shot = t1.elapsed().as_secs_f64();
    let checks = shot_figs::must_reach(&shot);

    // Plots.
    let mut plot_files: Vec<(String, String)> = Vec::new();
    let mut put = |name: String, caption: String, svg: Result<String, plots::PlotError>| {
        let svg = svg.map_err(|e| e.to_string())?;
        plots::write_svg(&a.out.join(&name), &svg).map_err(|e| e.to_string())?;
        plot_files.push((name, caption));
        Ok::<(), String>(())
    };
    for rep in &fig3 {
        let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
        for r in &rep.records {
            match series.iter_mut().find(|s| s.0 == r.method) {
                Some(s) => s.1.push((r.k as f64, r.auc)),
                None => series.push((r.method.to_string(), vec![(r.k as f64, r.auc)])),
            }
        }
        let (lo, _) = y_range(series.iter().flat_map(|s| s.1.iter().map(|p| p.1)));
        put(
            format!("fig3_auc_{}.svg", rep.pair),
            format!("Fig. 3, {}: AUC against k (q = {} blobs)", rep.pair, rep.landmarks.len()),
            plots::lines(
                &format!("Fig. 3 {} (q = {})", rep.pair, rep.landmarks.len()),
                "k",
                "AUC",
                &series,
                (lo, 1.0),
            ),
        )?;
    }
    for rep in &shot {
        let series: Vec<(String, Vec<f64>)> = rep
            .records
            .iter()
            .chain(&rep.references)
            .map(|r| (format!("{} ({})", r.method, f3(r.auc)), r.curve.clone()))
            .collect();
        put(
            format!("fig56_{}.svg", rep.pair),
            format!(
                "Figs. 5–6, {}: Princeton curves, SHOT q = {}, k = {} (references: pipeline, k = {})",
                rep.pair, rep.q, rep.setting.k, a.pipeline_k
            ),
            plots::princeton_curves(
                &format!("{} (SHOT q = {}, k = {})", rep.pair, rep.q, rep.setting.k),
                &series,
                0.25,
            ),
        )?;
    }
    if !shot.is_empty() {
        let groups: Vec<String> = shot.iter().map(|r| r.pair.clone()).collect();
        let mut names: Vec<String> = Vec::new();
        for r in shot.iter().flat_map(|r| r.records.iter().chain(&r.references)) {
            if !names.contains(&r.method) {
                names.push(r.method.clone());
            }
        }
        let series: Vec<(String, Vec<f64>)> = names
            .iter()
            .map(|m| {
                let v = shot
                    .iter()
                    .map(|rep| {
                        rep.records
                            .iter()
                            .chain(&rep.references)
                            .find(|r| &r.method == m)
                            .map_or(f64::NAN, |r| r.coverage_yx)
                    })
                    .collect();
                (m.clone(), v)
            })
            .collect();
        put(
            "fig7_coverage.svg".into(),
            "Fig. 7: coverage (area fraction of X hit by π_YX) of each method's map".into(),
            plots::grouped_bars("Fig. 7: coverage of X", "coverage", &groups, &series, 1.3),
        )?;
    }

    // report.json and index.md.
    let command: Vec<String> = std::env::args().collect();
    let command = command.join(" ");
    let commit = git_commit();
    let crates = crate_versions();
    let seconds_total = t0.elapsed().as_secs_f64();
    let load_end = loadavg();
    let report = json!({
        "experiment": "report",
        "command": command,
        "cfm_version": env!("CARGO_PKG_VERSION"),
        "git_commit": commit,
        "crates": crates,
        "settings": {
            "permutation_seed": a.seed, "fig3_k": a.fig3_k, "sigma": a.sigma,
            "landmarks": a.landmarks, "methods": a.methods, "cfm_max_iter": a.cfm_max_iter,
            "mu1": solvers.cfm.mu1, "mu2": solvers.cfm.mu2, "eps": solvers.cfm.eps,
            "human": {"k": a.human_k, "bins": a.human_bins, "q": 32 * (a.human_bins + 1)},
            "animal": {"k": a.animal_k, "bins": a.animal_bins, "q": 32 * (a.animal_bins + 1)},
            "pipeline_k": a.pipeline_k, "references": !a.no_references, "threads": a.threads,
            "auc": "mean of the cumulative curve on 101 thresholds in [0, 0.25] (geodesic / sqrt(area_X))",
            "coverage": "area fraction of X hit by pi_YX",
        },
        "seconds": {"total": seconds_total, "fig3": seconds_fig3, "shot": seconds_shot},
        "loadavg": {"start": load_start, "end": load_end},
        "fig3": fig3,
        "shot": shot,
        "must_reach": checks,
        "plots": plot_files.iter().map(|p| p.0.clone()).collect::<Vec<_>>(),
    });
    let text = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    write(&a.out.join("report.json"), &text)?;
    let md = index_md(
        &command,
        &commit,
        &crates,
        &fig3,
        &shot,
        &checks,
        &plot_files,
        seconds_total,
        (&load_start, &load_end),
    );
    write(&a.out.join("index.md"), &md)?;
    super::progress::line(&format!(
        "report written to {} in {:.1} s",
        a.out.display(),
        seconds_total
    ));
    Ok(())
}

fn write(p: &Path, body: &str) -> Result<(), String> {
    std::fs::write(p, body).map_err(|e| format!("{}: {e}", p.display()))
}

/// A y range for AUC plots: from a round value below the smallest AUC to 1.
fn y_range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let lo = vals.filter(|v| v.is_finite()).fold(1.0f64, f64::min);
    (((lo - 0.05) * 10.0).floor().max(0.0) / 10.0, 1.0)
}

#[allow(clippy::too_many_arguments)]
fn index_md(
    command: &str,
    commit: &str,
    crates: &serde_json::Map<String, serde_json::Value>,
    fig3: &[Fig3PairReport],
    shot: &[ShotPairReport],
    checks: &[shot_figs::MustReach],
    plots: &[(String, String)],
    seconds: f64,
    load: (&str, &str),
) -> String {
    let mut s = String::from("# cfm experiment report\n\n");
    s += &format!("* command: `{command}`\n");
    s += &format!("* cfm {} at git commit {commit}\n", env!("CARGO_PKG_VERSION"));
    let cr: Vec<String> =
        crates.iter().map(|(k, v)| format!("{k} {}", v.as_str().unwrap_or("?"))).collect();
    s += &format!("* crates: {}\n", cr.join(", "));
    s += &format!(
        "* wall time {seconds:.1} s; load average (1/5/15 min, running/total, last pid) at start `{}`, at end `{}`\n",
        load.0, load.1
    );
    s += "* every number is in `report.json`; AUC = mean of the cumulative error curve on 101 \
thresholds in [0, 0.25] of geodesic error / √area on the source; coverage = area fraction of \
the source hit by the target-to-source map. Targets are vertex-permuted (seeded) first.\n";

    if !shot.is_empty() {
        s += "\n## Figs. 5–7: SHOT inputs (FM, FMN, CFM) and the default pipeline\n\n";
        s += "| pair | n_X / n_Y | setting | q (kept) | k | method | AUC | mean err | coverage X | coverage Y | ‖C2C1−I‖/√k | s |\n";
        s += "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for rep in shot {
            for r in rep.records.iter().chain(&rep.references) {
                s += &format!(
                    "| {} | {} / {} | {} | {} ({}) | {} | {} | {} | {:.4} | {:.3} | {:.3} | {:.1e} | {:.2} |\n",
                    rep.pair,
                    rep.n_x,
                    rep.n_y,
                    rep.setting.name,
                    rep.q,
                    rep.q_kept,
                    r.k,
                    r.method,
                    f3(r.auc),
                    r.mean_error,
                    r.coverage_yx,
                    r.coverage_xy,
                    r.coupling_residual_rel,
                    r.seconds
                );
            }
        }
        s += "\n`pipeline-wks` is `cfm match` with its defaults (WKS, oriented FM at k = 20, \
ZoomOut to k = 100); `pipeline-shot` is the same with `--descriptors shot` (the setting's nb).\n";
    }
    if !checks.is_empty() {
        s += "\n## Must reach: CFM's AUC ≥ FM's and FMN's, CFM's coverage ≥ FM's (SHOT settings)\n\n";
        s += "| pair | AUC CFM | AUC FM | AUC FMN | AUC holds | coverage CFM | coverage FM | coverage holds |\n|---|---|---|---|---|---|---|---|\n";
        for c in checks {
            s += &format!(
                "| {} | {} | {} | {} | {} | {:.3} | {:.3} | {} |\n",
                c.pair,
                f3(c.auc_cfm),
                f3(c.auc_fm),
                f3(c.auc_fmn),
                if c.auc_holds { "yes" } else { "**no**" },
                c.coverage_cfm,
                c.coverage_fm,
                if c.coverage_holds { "yes" } else { "**no**" }
            );
        }
        let misses: Vec<&str> = checks
            .iter()
            .filter(|c| !(c.auc_holds && c.coverage_holds))
            .map(|c| c.pair.as_str())
            .collect();
        if misses.is_empty() {
            s += "\nThe paper's claim holds on every pair above.\n";
        } else {
            s += &format!(
                "\nThe paper's claim does **not** hold on: {} (numbers above; nothing was tuned on the ground truth).\n",
                misses.join(", ")
            );
        }
    }
    if !fig3.is_empty() {
        s += "\n## Fig. 3: Gaussian blobs, AUC against k\n";
        s += &fig3::markdown(fig3);
    }
    s += "\n## Plots\n\n";
    for (file, caption) in plots {
        s += &format!("* [{file}]({file}): {caption}\n\n  ![{file}]({file})\n");
    }
    s
}
