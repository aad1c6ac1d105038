//! The JSON report of a match, shared by the command-line tool and the service: `cfm match`
//! prints a [`MatchReport`] and `POST /match` answers one, so both print the same object (and
//! the service's OpenAPI document describes it from these types).
//!
//! Matrices are written as [`Matrix`] (`{rows, cols, order: "row-major", direction, data}`);
//! non-finite numbers (e.g. the objective of a closed-form method, NaN) become `null`.

use std::collections::BTreeMap;

use faer::MatRef;
use serde::{Deserialize, Serialize};

use crate::pipeline::{
    Diagnostics, MatchOptions, MatchResult, RetryCandidate, RetryStart, SampleSchedule,
    ScheduleScores,
};

/// Direction text of `C1` in reports.
pub const C1_DIRECTION: &str =
    "source -> target: maps source coefficients to target coefficients (C1 A = B)";
/// Direction text of `C2` in reports.
pub const C2_DIRECTION: &str =
    "target -> source: maps target coefficients to source coefficients (C2 B = A)";

/// A dense matrix, row-major. As input (the service's `/pointmap`), `order` may be omitted
/// (only `row-major` is accepted) and `direction` is ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Matrix {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Always `row-major`.
    #[serde(default = "row_major")]
    pub order: String,
    /// What the matrix maps (output only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<String>,
    /// `rows × cols` entries, row after row.
    pub data: Vec<f64>,
}

fn row_major() -> String {
    "row-major".into()
}

impl Matrix {
    /// The entries of `m`, row after row, with an optional `direction` text.
    pub fn new(m: MatRef<'_, f64>, direction: Option<&str>) -> Self {
        let data = (0..m.nrows()).flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)])).collect();
        Matrix {
            rows: m.nrows(),
            cols: m.ncols(),
            order: row_major(),
            direction: direction.map(str::to_owned),
            data,
        }
    }
}

/// `x` when finite, else `None` (written as `null`).
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Where a candidate of the orientation retry started from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema), schema(as = MatchRetryStart))]
#[serde(rename_all = "kebab-case")]
pub enum ReportRetryStart {
    /// The first run (descriptors as configured).
    Descriptors,
    /// Descriptors on half as many eigenpairs.
    HalfBand,
    /// The first run's map composed with the source's orientation-reversing self-map.
    Mirrored,
}

impl From<RetryStart> for ReportRetryStart {
    fn from(s: RetryStart) -> Self {
        match s {
            RetryStart::Descriptors => ReportRetryStart::Descriptors,
            RetryStart::HalfBand => ReportRetryStart::HalfBand,
            RetryStart::Mirrored => ReportRetryStart::Mirrored,
        }
    }
}

/// The samples a retry candidate's ZoomOut used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema), schema(as = MatchSampleSchedule))]
#[serde(rename_all = "lowercase")]
pub enum ReportSchedule {
    /// Every sample at every size.
    All,
    /// A leading part of the samples growing with the size.
    Growing,
}

impl From<SampleSchedule> for ReportSchedule {
    fn from(s: SampleSchedule) -> Self {
        match s {
            SampleSchedule::Growing => ReportSchedule::Growing,
            SampleSchedule::All | SampleSchedule::Both => ReportSchedule::All,
        }
    }
}

/// One candidate of the orientation retry.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema), schema(as = MatchRetryCandidate))]
pub struct RetryReport {
    /// Where it started.
    pub start: ReportRetryStart,
    /// Eigenpairs its descriptors were computed from.
    pub descr_k: usize,
    /// The samples its ZoomOut used.
    pub schedule: ReportSchedule,
    /// Orientation score of its map at the retry's decision size, its sample map carried to
    /// every target vertex (highest is kept; null when degenerate).
    pub orientation: Option<f64>,
    /// Spectral energy of that map under its functional map of that size (reported only).
    pub spectral_energy: Option<f64>,
    /// Whether it is the returned map.
    pub selected: bool,
}

impl From<&RetryCandidate> for RetryReport {
    fn from(c: &RetryCandidate) -> Self {
        RetryReport {
            start: c.start.into(),
            descr_k: c.descr_k,
            schedule: c.schedule.into(),
            orientation: finite(c.orientation),
            spectral_energy: finite(c.spectral_energy),
            selected: c.selected,
        }
    }
}

/// The scores of one sample schedule's map on the samples where the `both` schedule compares
/// the two, three quarters of the way from k_init to k (none needs ground truth; null when
/// not finite).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema), schema(as = MatchScheduleScores))]
pub struct ScheduleReport {
    /// The schedule.
    pub schedule: ReportSchedule,
    /// Orientation score of its sample map carried to every target vertex (higher is better).
    pub orientation: Option<f64>,
    /// Share of the source samples its sample map hits (higher is better).
    pub coverage: Option<f64>,
    /// Share of the target samples whose round trip through the samples returns to them
    /// (higher is better).
    pub round_trip: Option<f64>,
    /// `‖C2 C1 − I‖_F` with C2 fitted on the samples (lower is better).
    pub coupling_residual: Option<f64>,
    /// Whether it is the returned map (`growing` only when it is better on all four).
    pub selected: bool,
}

impl From<&ScheduleScores> for ScheduleReport {
    fn from(s: &ScheduleScores) -> Self {
        ScheduleReport {
            schedule: s.schedule.into(),
            orientation: finite(s.orientation),
            coverage: finite(s.coverage),
            round_trip: finite(s.round_trip),
            coupling_residual: finite(s.coupling_residual),
            selected: s.selected,
        }
    }
}

/// Pipeline diagnostics of a match (non-finite values are `null`).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema), schema(as = MatchDiagnostics))]
pub struct DiagnosticsReport {
    /// Iterations of the method's solver.
    pub iterations: usize,
    /// Final objective (null for closed-form methods).
    pub objective: Option<f64>,
    /// `‖C2 C1 − I‖_F` of the initial maps.
    pub coupling_residual_initial: Option<f64>,
    /// `‖C2 C1 − I‖_F` of the final maps.
    pub coupling_residual: Option<f64>,
    /// Descriptor columns used.
    pub descriptors: usize,
    /// ZoomOut energy of the final maps, `Σ_y m_y ‖Ψ[y] − (Φ C1ᵀ)[π_YX(y)]‖²` on unit-area
    /// shapes (no ground truth needed; lower is more consistent).
    pub spectral_energy: Option<f64>,
    /// Orientation score of `target_to_source` in [−1, 1]: +1 when every image triangle keeps
    /// its orientation, −1 for a mirror (left/right flipped) map (no ground truth needed; null
    /// when every image triangle is degenerate).
    pub orientation: Option<f64>,
    /// The candidates of the orientation retry, the first run first (empty when its score
    /// was not below `retry_below`).
    pub orientation_retry: Vec<RetryReport>,
    /// The two sample schedules' scores, `all` first, when they were compared (the `both`
    /// schedule, when the first run is kept; absent otherwise).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub schedules: Vec<ScheduleReport>,
    /// Present when the pair was matched through coarse proxies (meshes above the
    /// `proxy_above` threshold): the vertex counts the pipeline ran on. The point maps are
    /// lifted to every vertex; `c1`, `c2` and the other diagnostics are the proxies'.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub proxy: Option<ProxyReport>,
}

/// The meshes a proxied match ran on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema), schema(as = MatchProxy))]
pub struct ProxyReport {
    /// Vertices of the source the pipeline ran on (its proxy, or the source itself).
    pub source_vertices: usize,
    /// Vertices of the target the pipeline ran on.
    pub target_vertices: usize,
}

impl From<&Diagnostics> for DiagnosticsReport {
    fn from(d: &Diagnostics) -> Self {
        DiagnosticsReport {
            iterations: d.iterations,
            objective: finite(d.objective),
            coupling_residual_initial: finite(d.coupling_residual_initial),
            coupling_residual: finite(d.coupling_residual),
            descriptors: d.descriptors,
            spectral_energy: finite(d.spectral_energy),
            orientation: finite(d.orientation),
            orientation_retry: d.orientation_retry.iter().map(RetryReport::from).collect(),
            schedules: d.schedules.iter().map(ScheduleReport::from).collect(),
            proxy: d.proxy.map(|(s, t)| ProxyReport { source_vertices: s, target_vertices: t }),
        }
    }
}

/// The object printed by `cfm match` and returned by `POST /match`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema), schema(as = MatchResponse))]
pub struct MatchReport {
    /// The source: a path, an upload's file name (else `source`) or a mesh id.
    pub source: String,
    /// The target, likewise.
    pub target: String,
    /// Source vertices.
    pub n_source: usize,
    /// Target vertices.
    pub n_target: usize,
    /// Initial-map method: `fm`, `fm-reg`, `cfm` or `fmn`.
    pub method: String,
    /// Refinement: `none`, `zoomout` or `icp`.
    pub refine: String,
    /// Final basis size.
    pub k: usize,
    /// Initial basis size.
    pub k_init: usize,
    /// For each target vertex, a source vertex.
    pub target_to_source: Vec<u32>,
    /// For each source vertex, a target vertex.
    pub source_to_target: Vec<u32>,
    /// Final `C1` (k×k, source → target coefficients).
    pub c1: Matrix,
    /// Final `C2` (k×k, target → source coefficients).
    pub c2: Matrix,
    /// Diagnostics.
    pub diagnostics: DiagnosticsReport,
    /// Seconds per stage: the caller's (`read`, `eigenbases`, `total`) and the pipeline's
    /// (`descriptors`, `initial_maps`, `refine_and_pointmaps`, `orientation_retry`, …; on the
    /// default path `refine_and_pointmaps` is also split into `sampling`, `zoomout_samples`,
    /// `probe_search` and `full_resolution`; with proxies `proxy` and `lift`).
    pub seconds: BTreeMap<String, f64>,
}

/// The lowercase name of a serialisable unit enum (its serde spelling), or `""`.
fn serde_name<T: Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        _ => String::new(),
    }
}

impl MatchReport {
    /// The report of `r`, the match of `source` and `target` (labels: a path, an upload's
    /// name or a mesh id) run with `opts`. `seconds` are the caller's timings (for instance
    /// `read`, `eigenbases` and `total`); the pipeline's stages are added to them.
    pub fn new(
        source: &str,
        target: &str,
        opts: &MatchOptions,
        r: MatchResult,
        seconds: &[(&str, f64)],
    ) -> Self {
        let mut secs: BTreeMap<String, f64> =
            seconds.iter().map(|&(name, s)| (name.to_owned(), s)).collect();
        for &(name, s) in &r.seconds {
            secs.entry(name.to_owned()).or_insert(s);
        }
        MatchReport {
            source: source.to_owned(),
            target: target.to_owned(),
            n_source: r.source_to_target.len(),
            n_target: r.target_to_source.len(),
            method: serde_name(&opts.method),
            refine: opts.refine.name().to_owned(),
            k: opts.k,
            k_init: opts.k_init,
            c1: Matrix::new(r.c1.as_ref(), Some(C1_DIRECTION)),
            c2: Matrix::new(r.c2.as_ref(), Some(C2_DIRECTION)),
            diagnostics: DiagnosticsReport::from(&r.diagnostics),
            target_to_source: r.target_to_source,
            source_to_target: r.source_to_target,
            seconds: secs,
        }
    }
}

#[cfg(test)]
mod tests {
    use faer::Mat;

    use super::*;

    #[test]
    fn matrix_is_row_major() {
        let m = Mat::from_fn(2, 3, |i, j| (10 * i + j) as f64);
        let v = serde_json::to_value(Matrix::new(m.as_ref(), Some("d"))).unwrap();
        assert_eq!(v["rows"], 2);
        assert_eq!(v["cols"], 3);
        assert_eq!(v["order"], "row-major");
        assert_eq!(v["direction"], "d");
        assert_eq!(v["data"], serde_json::json!([0.0, 1.0, 2.0, 10.0, 11.0, 12.0]));
    }
}
