//! `edirl serve`: a small local web app over a maze session (see `edirl-session`).
//!
//! The page shows the maze the learner proposes; the person moves with the arrow keys or on-screen buttons,
//! can undo and restart, and submits. The server validates the demonstration, records it, and runs inference
//! and design in the background (the page polls the job's progress), then shows the updated posterior-mean
//! heatmap and the next maze. A history view lists every round.
//!
//! API (JSON; errors are `{"error": "..."}` with a 4xx/5xx status):
//! * `GET /api/state`: the session, the proposal, the posterior, the history, the background job.
//! * `POST /api/demonstrations` `{"id"?, "env", "steps": [[s, a], ...], "end"}`: record a demonstration (202).
//! * `POST /api/simulate`: ask the simulated expert for a demonstration in the proposed maze (202).
//! * `POST /api/propose`: (re)start inference and design if anything is pending (202).
//! * `GET /api/figures/{proposal,posterior-mean,posterior-sd}.png`.
//!
//! Requests are size-limited, every state, action and environment id is checked by the session, and files are
//! only read from a fixed whitelist inside the session folder. Handlers never panic on input.

use axum::extract::rejection::JsonRejection;
use axum::extract::{DefaultBodyLimit, Path as UrlPath, State};
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use edirl_birl::{PosteriorSummary, Trajectory};
use edirl_envset::EnvId;
use edirl_session::{Session, Source};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Largest accepted request body.
pub const MAX_BODY: usize = 256 * 1024;
/// Longest accepted demonstration.
pub const MAX_STEPS: usize = 1_000;

const INDEX: &str = include_str!("../web/index.html");
const APP_JS: &str = include_str!("../web/app.js");
const STYLE: &str = include_str!("../web/style.css");

/// The background job (inference and design).
#[derive(Debug, Clone, Serialize, Default)]
pub struct Job {
    /// `idle`, `running` or `failed`.
    pub state: &'static str,
    pub message: String,
    /// Fraction of MCMC steps done, while running.
    pub progress: f64,
}

pub struct AppState {
    pub session: Session,
    job: Mutex<Job>,
    done: AtomicU64,
    total: u64,
}

impl AppState {
    pub fn new(session: Session) -> Arc<Self> {
        let b = &session.config.birl;
        let total = (b.chains * (b.burn_in + b.steps)) as u64;
        Arc::new(AppState {
            session,
            job: Mutex::new(Job { state: "idle", ..Default::default() }),
            done: AtomicU64::new(0),
            total,
        })
    }

    fn job(&self) -> Job {
        let mut j = self.job.lock().map(|j| j.clone()).unwrap_or_default();
        if j.state == "running" {
            j.progress = (self.done.load(Ordering::Relaxed) as f64 / self.total.max(1) as f64).min(1.0);
        }
        j
    }
}

/// Start inference and design in the background unless already running. Returns whether it started.
pub fn start_job(st: &Arc<AppState>) -> bool {
    {
        let Ok(mut j) = st.job.lock() else { return false };
        if j.state == "running" {
            return false;
        }
        *j = Job { state: "running", message: "inference and design".into(), progress: 0.0 };
    }
    st.done.store(0, Ordering::Relaxed);
    let st2 = st.clone();
    std::thread::spawn(move || {
        let progress = |n: u64| {
            st2.done.fetch_add(n, Ordering::Relaxed);
        };
        let res = st2.session.propose(&progress);
        if let Ok(mut j) = st2.job.lock() {
            *j = match res {
                Ok(p) => Job { state: "idle", message: format!("proposed round {}", p.round), progress: 1.0 },
                Err(e) => Job { state: "failed", message: e.to_string(), progress: 0.0 },
            };
        }
        // Demonstrations may have arrived while we ran: go again if so.
        if let Ok(s) = st2.session.status() {
            if s.stale {
                start_job(&st2);
            }
        }
    });
    true
}

/// The app's routes.
pub fn router(st: Arc<AppState>) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX) }))
        .route("/app.js", get(|| async { ([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], APP_JS) }))
        .route("/style.css", get(|| async { ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], STYLE) }))
        .route("/api/state", get(state))
        .route("/api/demonstrations", post(demonstrate))
        .route("/api/simulate", post(simulate))
        .route("/api/propose", post(propose))
        .route("/api/figures/{name}", get(figure))
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .with_state(st)
}

struct ApiError(StatusCode, String);

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.0, Json(serde_json::json!({ "error": self.1 }))).into_response()
    }
}

fn bad(m: impl ToString) -> ApiError {
    ApiError(StatusCode::BAD_REQUEST, m.to_string())
}

fn internal(m: impl ToString) -> ApiError {
    ApiError(StatusCode::INTERNAL_SERVER_ERROR, m.to_string())
}

#[derive(Serialize)]
struct MazeView {
    grid: Vec<String>,
}

#[derive(Serialize)]
struct PosteriorView {
    mean: Vec<f64>,
    sd: Vec<f64>,
    /// As drawn in the heatmap: min-max scaled, one decimal, `null` on walls.
    scaled_mean: Vec<Option<f64>>,
    rhat_max: Option<f64>,
    ess_min: Option<f64>,
    acceptance: f64,
    n_samples: usize,
}

#[derive(Serialize)]
struct DemoView {
    id: String,
    env: EnvId,
    source: Source,
    states: Vec<usize>,
    actions: Vec<usize>,
}

#[derive(Serialize)]
struct RoundView {
    round: usize,
    env: EnvId,
    regret: Option<f64>,
    maze: Option<Vec<String>>,
    demonstrations: Vec<DemoView>,
    /// The estimate after this round's demonstrations, once computed.
    estimate: Option<PosteriorView>,
}

#[derive(Serialize)]
struct StateView {
    kind: &'static str,
    n_states: usize,
    n_actions: usize,
    actions: Vec<&'static str>,
    base: Option<MazeView>,
    start_state: Option<usize>,
    proposal: Option<edirl_session::Proposal>,
    posterior: Option<PosteriorView>,
    n_demos: usize,
    stale: bool,
    job: Job,
    history: Vec<RoundView>,
    can_simulate: bool,
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn posterior_view(s: &Session, p: &PosteriorSummary) -> PosteriorView {
    let scaled = s.scaled(&p.mean).unwrap_or_default();
    PosteriorView {
        mean: p.mean.clone(),
        sd: p.sd.clone(),
        scaled_mean: scaled.into_iter().map(finite).collect(),
        rhat_max: finite(p.rhat_max),
        ess_min: finite(p.ess_min),
        acceptance: p.acceptance,
        n_samples: p.n_samples,
    }
}

fn view(st: &AppState) -> Result<StateView, ApiError> {
    let s = &st.session;
    let status = s.status().map_err(internal)?;
    let history = s.history().map_err(internal)?;
    let demos = s.demos().map_err(internal)?;
    let mut rounds = Vec::new();
    for (k, h) in history.iter().enumerate() {
        let p = &h.proposal;
        let ds = demos
            .iter()
            .filter(|d| d.round == p.round)
            .map(|d| DemoView {
                id: d.id.clone(),
                env: d.trajectory.env.clone(),
                source: d.source,
                states: d.trajectory.steps.iter().map(|x| x.0).chain(d.trajectory.end).collect(),
                actions: d.trajectory.steps.iter().map(|x| x.1).collect(),
            })
            .collect();
        // The posterior designed with for the next round is the estimate after this one.
        let estimate = history.get(k + 1).and_then(|n| n.posterior.as_ref()).map(|ps| posterior_view(s, ps));
        rounds.push(RoundView {
            round: p.round,
            env: p.env.clone(),
            regret: finite(p.regret),
            maze: p.maze.clone(),
            demonstrations: ds,
            estimate,
        });
    }
    let maze = s.maze();
    Ok(StateView {
        kind: if maze.is_some() { "maze" } else { "files" },
        n_states: s.n_states(),
        n_actions: s.n_actions(),
        actions: if maze.is_some() { edirl_envs::maze::ACTIONS.iter().map(|m| m.name).collect() } else { vec![] },
        base: maze.map(|m| MazeView { grid: m.to_text().lines().map(str::to_string).collect() }),
        start_state: maze.map(|m| m.start_state()),
        proposal: status.proposal.clone(),
        posterior: status.posterior.as_ref().map(|p| posterior_view(s, p)),
        n_demos: status.n_demos,
        stale: status.stale,
        job: st.job(),
        history: rounds,
        can_simulate: s.simulated_reward().is_some(),
    })
}

async fn state(State(st): State<Arc<AppState>>) -> Result<Response, ApiError> {
    let st2 = st.clone();
    let v = tokio::task::spawn_blocking(move || view(&st2)).await.map_err(internal)??;
    Ok(([(header::CACHE_CONTROL, "no-store")], Json(v)).into_response())
}

/// A demonstration as the page sends it.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoRequest {
    pub id: Option<String>,
    pub env: String,
    pub steps: Vec<(usize, usize)>,
    pub end: Option<usize>,
}

#[derive(Serialize)]
struct Accepted {
    id: String,
    duplicate: bool,
    round: usize,
    job: Job,
}

async fn demonstrate(
    State(st): State<Arc<AppState>>,
    body: Result<Json<DemoRequest>, JsonRejection>,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    let Json(req) = body.map_err(|e| match e {
        JsonRejection::BytesRejection(_) => {
            ApiError(StatusCode::PAYLOAD_TOO_LARGE, format!("request larger than {MAX_BODY} bytes"))
        }
        other => bad(other.body_text()),
    })?;
    if req.steps.is_empty() || req.steps.len() > MAX_STEPS {
        return Err(bad(format!("steps: need 1 to {MAX_STEPS} steps, got {}", req.steps.len())));
    }
    if req.env.len() > 4096 {
        return Err(bad("env: too long"));
    }
    let t = Trajectory { env: EnvId(req.env), steps: req.steps, end: req.end };
    let st2 = st.clone();
    let o = tokio::task::spawn_blocking(move || st2.session.observe(t, req.id, Source::Human))
        .await
        .map_err(internal)?
        .map_err(bad)?;
    Ok(accepted(&st, o))
}

async fn simulate(State(st): State<Arc<AppState>>) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    let st2 = st.clone();
    let o = tokio::task::spawn_blocking(move || {
        let t = st2.session.simulate()?;
        st2.session.observe(t, None, Source::Simulated)
    })
    .await
    .map_err(internal)?
    .map_err(bad)?;
    Ok(accepted(&st, o))
}

/// Start the job for a new demonstration and answer 202.
fn accepted(st: &Arc<AppState>, o: edirl_session::Observed) -> (StatusCode, Json<Accepted>) {
    if !o.duplicate {
        start_job(st);
    }
    (
        StatusCode::ACCEPTED,
        Json(Accepted { id: o.record.id, duplicate: o.duplicate, round: o.record.round, job: st.job() }),
    )
}

async fn propose(State(st): State<Arc<AppState>>) -> (StatusCode, Json<Job>) {
    start_job(&st);
    (StatusCode::ACCEPTED, Json(st.job()))
}

/// Figures served from the session folder: a fixed whitelist, nothing else.
const FIGURES: [&str; 3] = ["proposal.png", "posterior-mean.png", "posterior-sd.png"];

async fn figure(State(st): State<Arc<AppState>>, UrlPath(name): UrlPath<String>) -> Result<Response, ApiError> {
    let Some(&file) = FIGURES.iter().find(|&&f| f == name) else {
        return Err(ApiError(StatusCode::NOT_FOUND, format!("no figure `{name}`")));
    };
    let path = st.session.dir.join(file);
    match tokio::fs::read(&path).await {
        Ok(bytes) => {
            Ok(([(header::CONTENT_TYPE, "image/png"), (header::CACHE_CONTROL, "no-store")], bytes).into_response())
        }
        Err(_) => Err(ApiError(StatusCode::NOT_FOUND, format!("`{name}` has not been drawn yet"))),
    }
}

/// Serve `session` on `bind` until interrupted (Ctrl-C; other signals end the process at once, which is safe
/// because every session write is atomic). Starts inference and design at once if needed.
pub async fn serve(session: Session, bind: &str, on_ready: impl FnOnce(std::net::SocketAddr)) -> std::io::Result<()> {
    let st = AppState::new(session);
    if st.session.status().map(|s| s.proposal.is_none() || s.stale).unwrap_or(true) {
        start_job(&st);
    }
    let listener = tokio::net::TcpListener::bind(bind).await?;
    on_ready(listener.local_addr()?);
    axum::serve(listener, router(st))
        .with_graceful_shutdown(async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
}
