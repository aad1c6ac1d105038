//! `POST /evaluate`: a point map scored against a ground truth, the numbers behind the
//! viewer's heat map and Princeton curve (and `cfm eval`'s).

use axum::Json;
use axum::extract::State;
use serde::Deserialize;
use utoipa::ToSchema;

use super::{JsonRequest, ParamProblems, Shared, compute, stored};
use crate::eval::{self, CurveOptions, EvalError, Evaluation};
use crate::service::problem::Problem;

/// `POST /evaluate`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct EvaluateRequest {
    /// Id of the stored source mesh X: the errors are heat-method geodesic distances on it,
    /// divided by the square root of its area.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub source: String,
    /// The map to score: for each target vertex, a source vertex (the `target_to_source` of a
    /// `/match` answer).
    #[schema(min_items = 1)]
    pub target_to_source: Vec<u32>,
    /// The ground truth as the text of a truth file (0-based): lines
    /// `target_vertex source_vertex`, or exactly one source vertex per target vertex.
    #[schema(min_length = 1)]
    pub truth: String,
    /// Largest threshold of the curve, in units of √area of the source (default 0.25).
    #[serde(default = "default_t_max")]
    #[schema(exclusive_minimum = 0, maximum = 10)]
    pub t_max: f64,
    /// Score about this many truth rows, evenly spaced (every ⌈rows/N⌉-th); 0, the default,
    /// scores all. Each distinct true source vertex costs one heat solve.
    #[serde(default)]
    #[schema(minimum = 0)]
    pub rows: usize,
}

fn default_t_max() -> f64 {
    0.25
}

/// Geodesic errors of a target→source point map against a ground truth, with the Princeton
/// curve and its area.
#[utoipa::path(
    post,
    path = "/evaluate",
    tag = "compute",
    request_body = EvaluateRequest,
    responses(
        (status = 200, description = "One error per scored truth row (`rows` names their target vertices), the mean, the curve and its area", body = Evaluation),
        ParamProblems,
    )
)]
pub(crate) async fn evaluate(
    State(state): Shared,
    JsonRequest(_, r): JsonRequest<EvaluateRequest>,
) -> Result<Json<Evaluation>, Problem> {
    let m = stored(&state, "source", &r.source).await?;
    let n_x = m.mesh.n_vertices();
    if let Some((i, &x)) = r.target_to_source.iter().enumerate().find(|&(_, &x)| x as usize >= n_x)
    {
        return Err(Problem::invalid(
            "target_to_source",
            format!(
                "target_to_source[{i}] is {x}, but the source has {n_x} vertices (0 to {})",
                n_x - 1
            ),
        ));
    }
    let truth = eval::parse_truth(&r.truth, r.target_to_source.len(), n_x)
        .map_err(|e| Problem::invalid("truth", format!("truth: {e}")))?;
    let truth = eval::thin_rows(truth, r.rows);
    let curve = CurveOptions { t_max: r.t_max, steps: 101 };
    let result = compute(&state, move |cancel| {
        eval::evaluate_map(&m.mesh, &r.target_to_source, &truth, &curve, &|| cancel.is_set())
    })
    .await?;
    match result {
        Ok(ev) => Ok(Json(ev)),
        Err(EvalError::Cancelled) => Err(Problem::deadline()),
        Err(e) => Err(Problem::computation_failed(e.to_string()).with_field("source")),
    }
}
