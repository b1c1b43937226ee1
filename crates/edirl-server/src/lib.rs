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
//! * `POST /api/simulate` `{}`: ask the simulated expert for a demonstration in the proposed maze (202).
//! * `POST /api/propose` `{}`: (re)start inference and design if anything is pending (202).
//! * `GET /api/figures/{proposal,posterior-mean,posterior-sd}.png`.
//!
//! Requests are size-limited, every state, action and environment id is checked by the session, and files are
//! only read from a fixed whitelist inside the session folder. Handlers never panic on input.
//!
//! Other web pages must not drive the server through the visitor's browser (see [`Access`]): every request
//! must name the server itself in `Host` (against DNS rebinding), and a state-changing request (any method but
//! GET and HEAD) is refused if it comes from another origin (`Origin`, `Sec-Fetch-Site`) or is not JSON
//! (`Content-Type: application/json`, which a cross-site form cannot send and a cross-site script can only
//! send after a CORS preflight the server never answers). Every response carries a Content-Security-Policy
//! ([`CSP`]), `X-Frame-Options: DENY`, `X-Content-Type-Options: nosniff` and `Referrer-Policy: no-referrer`.

use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, JsonRejection};
use axum::extract::{DefaultBodyLimit, Path as UrlPath, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use edirl_birl::{PosteriorSummary, Trajectory};
use edirl_envset::EnvId;
use edirl_session::{Session, SessionError, Source};
use serde::{Deserialize, Serialize};
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Largest accepted request body.
pub const MAX_BODY: usize = 256 * 1024;
/// Longest accepted demonstration.
pub const MAX_STEPS: usize = 1_000;

const INDEX: &str = include_str!("../web/index.html");
const APP_JS: &str = include_str!("../web/app.js");
const STYLE: &str = include_str!("../web/style.css");

/// The Content-Security-Policy of every response: the page loads its script, style sheet and figures from the
/// server itself and nothing else (the `data:` image is its empty favicon); no inline script or style, no
/// framing, no form submission, no plugins.
pub const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; \
                       connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// Which requests the server accepts: the `Host` values that name the address it is bound to.
///
/// Always the bound address itself (`127.0.0.1:PORT`, `[::1]:PORT`, `192.168.1.5:PORT`) and the host name
/// given to `--bind` (`localhost:8080`); for a loopback or wildcard address also `localhost:PORT`,
/// `127.0.0.1:PORT` and `[::1]:PORT`; for a wildcard address (`0.0.0.0`, `::`) any IP literal with the port,
/// since the machine's own addresses are not known in advance. A DNS-rebinding page reaches the server under
/// its own host name, never under an IP literal, so none of these can be an attacker's.
#[derive(Debug, Clone)]
pub struct Access {
    port: u16,
    /// Lowercase host names and IP literals (IPv6 in brackets), without the port.
    names: Vec<String>,
    any_ip: bool,
}

/// An IP address as it appears in a `Host` header (IPv6 in brackets).
fn ip_literal(ip: IpAddr) -> String {
    match ip {
        IpAddr::V4(v4) => v4.to_string(),
        IpAddr::V6(v6) => format!("[{v6}]"),
    }
}

/// Split `host[:port]` (IPv6 in brackets); no port means 80. `None` if malformed.
fn split_host(h: &str) -> Option<(String, u16)> {
    let h = h.trim().to_ascii_lowercase();
    let (name, port) = if h.starts_with('[') {
        let end = h.find(']')?;
        let rest = &h[end + 1..];
        let port = match rest.strip_prefix(':') {
            Some(p) => p.parse().ok()?,
            None if rest.is_empty() => 80,
            None => return None,
        };
        (h[..=end].to_string(), port)
    } else {
        match h.rsplit_once(':') {
            Some((n, p)) => (n.to_string(), p.parse().ok()?),
            None => (h.clone(), 80),
        }
    };
    (!name.is_empty()).then_some((name, port))
}

impl Access {
    /// Access for a server listening on `addr`, started with `--bind bind`.
    pub fn new(addr: SocketAddr, bind: &str) -> Access {
        let ip = addr.ip();
        let mut names = vec![ip_literal(ip)];
        if ip.is_loopback() || ip.is_unspecified() {
            names.extend(["localhost", "127.0.0.1", "[::1]"].map(String::from));
        }
        if let Some((name, _)) = split_host(bind) {
            if name.parse::<IpAddr>().is_err() && !name.starts_with('[') {
                names.push(name);
            }
        }
        Access { port: addr.port(), names, any_ip: ip.is_unspecified() }
    }

    /// Whether a `Host` header value names this server.
    pub fn host_ok(&self, host: &str) -> bool {
        let Some((name, port)) = split_host(host) else { return false };
        if port != self.port {
            return false;
        }
        let bare = name.trim_start_matches('[').trim_end_matches(']');
        self.names.contains(&name) || (self.any_ip && bare.parse::<IpAddr>().is_ok())
    }

    /// Check a request: `Err` with the status and message to refuse it with.
    fn check(&self, method: &Method, headers: &HeaderMap, uri_host: Option<&str>) -> Result<(), ApiError> {
        let forbid = |m: String| ApiError(StatusCode::FORBIDDEN, m);
        let host = match headers.get(header::HOST) {
            Some(h) => h.to_str().map_err(|_| forbid("Host: not text".into()))?,
            None => uri_host.ok_or_else(|| forbid("Host: missing".into()))?,
        };
        if !self.host_ok(host) {
            return Err(forbid(format!(
                "Host `{host}` does not name this server (use http://127.0.0.1:{}/ or the --bind address)",
                self.port
            )));
        }
        if matches!(*method, Method::GET | Method::HEAD) {
            return Ok(());
        }
        // State-changing requests: from this very origin only.
        if let Some(origin) = headers.get(header::ORIGIN) {
            let same = origin.to_str().is_ok_and(|o| o.eq_ignore_ascii_case(&format!("http://{host}")));
            if !same {
                return Err(forbid(format!(
                    "Origin `{}` is not this server: requests from other web pages are refused",
                    origin.to_str().unwrap_or("?")
                )));
            }
        }
        if let Some(site) = headers.get("sec-fetch-site") {
            if !matches!(site.to_str(), Ok("same-origin") | Ok("none")) {
                return Err(forbid("Sec-Fetch-Site: requests from other web pages are refused".into()));
            }
        }
        let json = headers
            .get(header::CONTENT_TYPE)
            .and_then(|c| c.to_str().ok())
            .and_then(|c| c.split(';').next())
            .is_some_and(|m| m.trim().eq_ignore_ascii_case("application/json"));
        if !json {
            return Err(ApiError(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                format!("{method} requests need `Content-Type: application/json`"),
            ));
        }
        Ok(())
    }
}

/// The middleware: refuse what [`Access::check`] refuses, and add the security headers to every response.
async fn guard(State(access): State<Arc<Access>>, req: Request, next: Next) -> Response {
    let uri_host = req.uri().authority().map(|a| a.as_str().to_string());
    let mut resp = match access.check(req.method(), req.headers(), uri_host.as_deref()) {
        Ok(()) => next.run(req).await,
        Err(e) => e.into_response(),
    };
    let h = resp.headers_mut();
    h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CSP));
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    // Other sites may not embed the state or the figures either (no-cors image or script loads).
    h.insert("cross-origin-resource-policy", HeaderValue::from_static("same-origin"));
    resp
}

/// A one-line warning when `addr` is reachable from other machines (not loopback): the server has no
/// authentication, so anyone who can connect can record demonstrations and start jobs.
pub fn bind_warning(addr: SocketAddr) -> Option<String> {
    (!addr.ip().is_loopback()).then(|| {
        format!(
            "warning: listening on {addr}, which other machines can reach; anyone who can connect can record \
             demonstrations and start jobs (there is no authentication); bind to 127.0.0.1 unless that is intended"
        )
    })
}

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
///
/// The session is locked only while it is read and written, so demonstrations are recorded while the job
/// runs; a run they supersede writes nothing ([`SessionError::Superseded`]) and starts again with them.
pub fn start_job(st: &Arc<AppState>) -> bool {
    {
        let Ok(mut j) = st.job.lock() else { return false };
        if j.state == "running" {
            return false;
        }
        *j = Job { state: "running", message: "inference and design".into(), progress: 0.0 };
    }
    let st2 = st.clone();
    std::thread::spawn(move || {
        let progress = |n: u64| {
            st2.done.fetch_add(n, Ordering::Relaxed);
        };
        let res = loop {
            st2.done.store(0, Ordering::Relaxed);
            match st2.session.propose(&progress) {
                Err(SessionError::Superseded) => continue,
                other => break other,
            }
        };
        let ok = res.is_ok();
        if let Ok(mut j) = st2.job.lock() {
            *j = match res {
                Ok(p) => Job { state: "idle", message: format!("proposed round {}", p.round), progress: 1.0 },
                Err(e) => Job { state: "failed", message: e.to_string(), progress: 0.0 },
            };
        }
        // Demonstrations that arrived after the last run read the session, while the job was still marked
        // running (so they did not start one): go again. Not after a failure, which would only repeat.
        if ok && st2.session.status().is_ok_and(|s| s.stale) {
            start_job(&st2);
        }
    });
    true
}

/// The app's routes, behind the [`Access`] checks and the security headers.
pub fn router(st: Arc<AppState>, access: Access) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX) }))
        .route("/app.js", get(|| async { ([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], APP_JS) }))
        .route("/style.css", get(|| async { ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], STYLE) }))
        .route("/api/state", get(state))
        .route("/api/demonstrations", post(demonstrate))
        .route("/api/simulate", post(simulate))
        .route("/api/propose", post(propose))
        .route("/api/figures/{name}", get(figure))
        .fallback(|| async { ApiError(StatusCode::NOT_FOUND, "no such page".into()) })
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .layer(axum::middleware::from_fn_with_state(Arc::new(access), guard))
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
    let snap = s.snapshot().map_err(internal)?;
    let status = snap.status();
    let (history, demos) = (&snap.history, &snap.demos);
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
        JsonRejection::BytesRejection(_) => too_large(),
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

fn too_large() -> ApiError {
    ApiError(StatusCode::PAYLOAD_TOO_LARGE, format!("request larger than {MAX_BODY} bytes"))
}

/// The body of a request without parameters: empty or `{}`.
fn no_params(body: Result<Bytes, BytesRejection>) -> Result<(), ApiError> {
    let body = body.map_err(|_| too_large())?;
    if body.iter().all(u8::is_ascii_whitespace) {
        return Ok(());
    }
    match serde_json::from_slice::<serde_json::Value>(&body) {
        Ok(serde_json::Value::Object(m)) if m.is_empty() => Ok(()),
        _ => Err(bad("this request takes no parameters: send `{}`")),
    }
}

async fn simulate(
    State(st): State<Arc<AppState>>,
    body: Result<Bytes, BytesRejection>,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    no_params(body)?;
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

async fn propose(
    State(st): State<Arc<AppState>>,
    body: Result<Bytes, BytesRejection>,
) -> Result<(StatusCode, Json<Job>), ApiError> {
    no_params(body)?;
    start_job(&st);
    Ok((StatusCode::ACCEPTED, Json(st.job())))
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
/// because every session write is atomic). Starts inference and design at once if needed. `on_ready` gets the
/// bound address (print [`bind_warning`] there).
pub async fn serve(session: Session, bind: &str, on_ready: impl FnOnce(std::net::SocketAddr)) -> std::io::Result<()> {
    let st = AppState::new(session);
    if st.session.status().map(|s| s.proposal.is_none() || s.stale).unwrap_or(true) {
        start_job(&st);
    }
    let listener = tokio::net::TcpListener::bind(bind).await?;
    let addr = listener.local_addr()?;
    on_ready(addr);
    axum::serve(listener, router(st, Access::new(addr, bind)))
        .with_graceful_shutdown(async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
}
