//! The HTTP API end to end, in process (tower's `oneshot`): state, demonstrations (valid, invalid, duplicate,
//! oversized), the simulated expert, the background job, figures and the path whitelist.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use edirl_envs::maze::MazeLayout;
use edirl_server::{router, AppState};
use edirl_session::{Session, SessionSettings};
use http_body_util::BodyExt;
use std::sync::Arc;
use tower::ServiceExt;

fn small() -> SessionSettings {
    let mut s = SessionSettings::default();
    s.birl.burn_in = 300;
    s.birl.steps = 300;
    s.birl.thin = 1;
    s.design_samples = 30;
    s.candidates = 5;
    s
}

async fn call(st: &Arc<AppState>, method: &str, uri: &str, body: Option<String>) -> (StatusCode, Vec<u8>) {
    let mut req = Request::builder().method(method).uri(uri);
    if body.is_some() {
        req = req.header("content-type", "application/json");
    }
    let resp =
        router(st.clone()).oneshot(req.body(body.map(Body::from).unwrap_or_else(Body::empty)).unwrap()).await.unwrap();
    let status = resp.status();
    (status, resp.into_body().collect().await.unwrap().to_bytes().to_vec())
}

async fn json(st: &Arc<AppState>, method: &str, uri: &str, body: Option<String>) -> (StatusCode, serde_json::Value) {
    let (s, b) = call(st, method, uri, body).await;
    (s, serde_json::from_slice(&b).unwrap_or(serde_json::Value::Null))
}

async fn wait_idle(st: &Arc<AppState>) -> serde_json::Value {
    for _ in 0..600 {
        let (_, v) = json(st, "GET", "/api/state", None).await;
        if v["job"]["state"] != "running" && !v["stale"].as_bool().unwrap() && !v["proposal"].is_null() {
            return v;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    panic!("the background job did not finish");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn api_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let session = Session::create_maze(dir.path(), &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 5).unwrap();
    let st = AppState::new(session);

    // The page and its assets.
    let (s, _) = call(&st, "GET", "/", None).await;
    assert_eq!(s, StatusCode::OK);
    // Nothing proposed yet: start the job and wait.
    let (s, _) = json(&st, "POST", "/api/propose", None).await;
    assert_eq!(s, StatusCode::ACCEPTED);
    let v = wait_idle(&st).await;
    assert_eq!(v["kind"], "maze");
    assert_eq!(v["n_states"], 81);
    assert_eq!(v["proposal"]["round"], 1);
    let env = v["proposal"]["env"].as_str().unwrap().to_string();
    let start = v["start_state"].as_u64().unwrap();

    // Invalid demonstrations: each a clear 4xx, nothing recorded.
    let cases = [
        (format!(r#"{{"env": "{env}", "steps": [[{start}, 9]], "end": {start}}}"#), "action 9 is out of range"),
        (format!(r#"{{"env": "{env}", "steps": [[999, 0]], "end": 999}}"#), "state 999 is out of range"),
        (format!(r#"{{"env": "nowhere", "steps": [[{start}, 0]], "end": {start}}}"#), "env"),
        (format!(r#"{{"env": "{env}", "steps": [[{start}, 2]], "end": {}}}"#, start + 2), "cannot lead to state"),
        (format!(r#"{{"env": "{env}", "steps": [], "end": {start}}}"#), "steps"),
        (format!(r#"{{"env": "{env}", "steps": [[{start}, 0]], "end": {start}, "extra": 1}}"#), "extra"),
        ("{not json".to_string(), ""),
        (format!(r#"{{"id": "../../etc", "env": "{env}", "steps": [[{start}, 0]], "end": {start}}}"#), "id"),
    ];
    for (body, needle) in &cases {
        let (s, v) = json(&st, "POST", "/api/demonstrations", Some(body.clone())).await;
        assert!(s.is_client_error(), "{body}: {s}");
        assert!(v["error"].as_str().unwrap_or("").contains(needle), "{body}: {v}");
    }
    let big = format!(r#"{{"env": "{env}", "steps": [{}], "end": 0}}"#, vec!["[10, 0]"; 60_000].join(","));
    let (s, _) = json(&st, "POST", "/api/demonstrations", Some(big)).await;
    assert_eq!(s, StatusCode::PAYLOAD_TOO_LARGE);
    let (_, v) = json(&st, "GET", "/api/state", None).await;
    assert_eq!(v["n_demos"], 0);

    // A valid demonstration (stay twice), then the same id again: recorded once.
    let good =
        format!(r#"{{"id": "attempt-1", "env": "{env}", "steps": [[{start}, 0], [{start}, 0]], "end": {start}}}"#);
    let (s, v) = json(&st, "POST", "/api/demonstrations", Some(good.clone())).await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["duplicate"], false);
    assert_eq!(v["round"], 1);
    let (_, v) = json(&st, "POST", "/api/demonstrations", Some(good)).await;
    assert_eq!(v["duplicate"], true);
    let v = wait_idle(&st).await;
    assert_eq!(v["n_demos"], 1);
    assert_eq!(v["proposal"]["round"], 2);
    assert!(v["posterior"]["scaled_mean"].as_array().unwrap().len() == 81);
    assert_eq!(v["history"][0]["demonstrations"][0]["id"], "attempt-1");
    assert!(!v["history"][0]["estimate"].is_null());

    // The simulated expert demonstrates in the new proposal.
    let (s, v) = json(&st, "POST", "/api/simulate", None).await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["round"], 2);
    let v = wait_idle(&st).await;
    assert_eq!(v["n_demos"], 2);
    assert_eq!(v["proposal"]["round"], 3);

    // Figures: whitelisted names only.
    let (s, png) = call(&st, "GET", "/api/figures/posterior-mean.png", None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(&png[1..4], b"PNG");
    for bad in ["/api/figures/session.json", "/api/figures/..%2Fsession.json", "/api/figures/%2Fetc%2Fpasswd"] {
        let (s, _) = call(&st, "GET", bad, None).await;
        assert_eq!(s, StatusCode::NOT_FOUND, "{bad}");
    }
    let (s, _) = call(&st, "GET", "/api/nothing", None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
}
