//! The HTTP API end to end, in process (tower's `oneshot`): state, demonstrations (valid, invalid, duplicate,
//! oversized), the simulated expert, the background job, figures and the path whitelist; the cross-site
//! defences (Host, Origin, JSON only) and the security headers; demonstrations during a running job.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use edirl_envs::maze::MazeLayout;
use edirl_server::{bind_warning, router, Access, AppState, CSP};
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

/// The address the tests pretend the server is bound to.
const HOST: &str = "127.0.0.1:8080";

fn access() -> Access {
    Access::new(HOST.parse().unwrap(), HOST)
}

/// A request with exactly these headers (no defaults).
async fn raw(
    st: &Arc<AppState>,
    method: &str,
    uri: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> (StatusCode, axum::http::HeaderMap, serde_json::Value) {
    let mut req = Request::builder().method(method).uri(uri);
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    let body = body.map(|b| Body::from(b.to_string())).unwrap_or_else(Body::empty);
    let resp = router(st.clone(), access()).oneshot(req.body(body).unwrap()).await.unwrap();
    let (status, h) = (resp.status(), resp.headers().clone());
    let bytes = resp.into_body().collect().await.unwrap().to_bytes();
    (status, h, serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null))
}

/// A request as the page sends it: Host, and for a body (or any POST) same-origin JSON.
async fn call(st: &Arc<AppState>, method: &str, uri: &str, body: Option<String>) -> (StatusCode, Vec<u8>) {
    let mut req = Request::builder().method(method).uri(uri).header("host", HOST);
    if body.is_some() || method == "POST" {
        req = req.header("content-type", "application/json").header("origin", format!("http://{HOST}"));
    }
    let resp = router(st.clone(), access())
        .oneshot(req.body(body.map(Body::from).unwrap_or_else(Body::empty)).unwrap())
        .await
        .unwrap();
    let status = resp.status();
    (status, resp.into_body().collect().await.unwrap().to_bytes().to_vec())
}

async fn json(st: &Arc<AppState>, method: &str, uri: &str, body: Option<String>) -> (StatusCode, serde_json::Value) {
    let (s, b) = call(st, method, uri, body).await;
    (s, serde_json::from_slice(&b).unwrap_or(serde_json::Value::Null))
}

async fn wait_idle(st: &Arc<AppState>) -> serde_json::Value {
    for _ in 0..2400 {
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
        (format!(r#"{{"env": "{env}", "steps": [[{}, 0]], "end": {}}}"#, start + 1, start + 1), "start state"),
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

fn assert_security_headers(h: &axum::http::HeaderMap, what: &str) {
    assert_eq!(h["content-security-policy"], CSP, "{what}");
    assert!(CSP.contains("frame-ancestors 'none'") && CSP.contains("default-src 'none'"));
    assert_eq!(h["x-frame-options"], "DENY", "{what}");
    assert_eq!(h["x-content-type-options"], "nosniff", "{what}");
    assert_eq!(h["referrer-policy"], "no-referrer", "{what}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cross_site_requests_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let session = Session::create_maze(dir.path(), &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 5).unwrap();
    let start = session.maze().unwrap().start_state();
    let st = AppState::new(session);
    let me = format!("http://{HOST}");
    let demo = format!(r#"{{"env": "base", "steps": [[{start}, 0]], "end": {start}}}"#);

    // The page, an asset, the state, a 404 and a refusal all carry the headers.
    for uri in ["/", "/app.js", "/api/state", "/api/nothing"] {
        let (_, h, _) = raw(&st, "GET", uri, &[("host", HOST)], None).await;
        assert_security_headers(&h, uri);
    }
    let (s, h, _) = raw(&st, "GET", "/", &[("host", "evil.example:8080")], None).await;
    assert_eq!(s, StatusCode::FORBIDDEN);
    assert_security_headers(&h, "a refused request");

    // DNS rebinding: any route, GET included, under another host name (or port) is refused.
    for host in ["evil.example:8080", "evil.example", "127.0.0.1:9999", "localhost.evil.example:8080", "[::2]:8080"] {
        for (method, uri) in [("GET", "/"), ("GET", "/api/state"), ("GET", "/api/figures/proposal.png")] {
            let (s, _, v) = raw(&st, method, uri, &[("host", host)], None).await;
            assert_eq!(s, StatusCode::FORBIDDEN, "{host} {uri}");
            assert!(v["error"].as_str().unwrap().contains("Host"), "{v}");
        }
    }
    let (s, _, _) = raw(&st, "GET", "/api/state", &[], None).await;
    assert_eq!(s, StatusCode::FORBIDDEN, "no Host at all");
    for host in [HOST, "localhost:8080", "LocalHost:8080", "[::1]:8080"] {
        let (s, _, _) = raw(&st, "GET", "/api/state", &[("host", host)], None).await;
        assert_eq!(s, StatusCode::OK, "{host}");
    }

    // State-changing requests from another origin, or not JSON, are refused (the issue's curl, and variants).
    let json = ("content-type", "application/json");
    let form = ("content-type", "application/x-www-form-urlencoded");
    type Case<'a> = (&'a str, Vec<(&'a str, &'a str)>, &'a str, StatusCode);
    let refused: [Case; 9] = [
        ("/api/simulate", vec![("host", HOST), ("origin", "http://evil.example"), form], "x=1", StatusCode::FORBIDDEN),
        ("/api/simulate", vec![("host", HOST), ("origin", "http://evil.example"), json], "{}", StatusCode::FORBIDDEN),
        ("/api/propose", vec![("host", HOST), ("origin", "http://evil.example"), json], "{}", StatusCode::FORBIDDEN),
        ("/api/demonstrations", vec![("host", HOST), ("origin", "null"), json], &demo, StatusCode::FORBIDDEN),
        (
            "/api/demonstrations",
            vec![("host", HOST), ("origin", "http://localhost:8080"), json],
            &demo,
            StatusCode::FORBIDDEN,
        ),
        (
            "/api/demonstrations",
            vec![("host", HOST), ("sec-fetch-site", "cross-site"), json],
            &demo,
            StatusCode::FORBIDDEN,
        ),
        ("/api/demonstrations", vec![("host", HOST), form], "x=1", StatusCode::UNSUPPORTED_MEDIA_TYPE),
        (
            "/api/demonstrations",
            vec![("host", HOST), ("content-type", "text/plain")],
            &demo,
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
        ),
        ("/api/simulate", vec![("host", HOST)], "", StatusCode::UNSUPPORTED_MEDIA_TYPE),
    ];
    for (uri, headers, body, want) in &refused {
        let (s, h, v) = raw(&st, "POST", uri, headers, Some(body)).await;
        assert_eq!(s, *want, "{uri} {headers:?}: {v}");
        assert!(v["error"].is_string(), "{uri}: a JSON error: {v}");
        assert_security_headers(&h, uri);
    }
    let (s, _, _) = raw(&st, "POST", "/api/propose", &[("host", "evil.example:8080"), json], Some("{}")).await;
    assert_eq!(s, StatusCode::FORBIDDEN, "rebinding on a POST");
    // Nothing was recorded and no job was started.
    let (_, _, v) = raw(&st, "GET", "/api/state", &[("host", HOST)], None).await;
    assert_eq!(v["n_demos"], 0, "{v}");
    assert_eq!(v["job"]["state"], "idle", "{v}");
    // Parameterless requests take `{}` or nothing, not other data.
    let (s, _, _) = raw(&st, "POST", "/api/propose", &[("host", HOST), json], Some(r#"{"x": 1}"#)).await;
    assert_eq!(s, StatusCode::BAD_REQUEST);

    // Same-origin JSON, as the page sends it (with or without Origin, which curl omits), is accepted.
    let same = vec![("host", HOST), ("origin", me.as_str()), ("sec-fetch-site", "same-origin"), json];
    let (s, _, v) = raw(&st, "POST", "/api/demonstrations", &same, Some(&demo)).await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    let (s, _, v) = raw(&st, "POST", "/api/simulate", &[("host", HOST), json], Some("")).await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    let (_, _, v) = raw(&st, "GET", "/api/state", &[("host", HOST)], None).await;
    assert_eq!(v["n_demos"], 2, "{v}");
}

#[test]
fn host_names_and_bind_warning() {
    let any = Access::new("0.0.0.0:8080".parse().unwrap(), "0.0.0.0:8080");
    assert!(any.host_ok("192.168.1.5:8080") && any.host_ok("[fe80::1]:8080") && any.host_ok("localhost:8080"));
    assert!(!any.host_ok("evil.example:8080") && !any.host_ok("192.168.1.5:8081") && !any.host_ok("192.168.1.5"));
    let lan = Access::new("192.168.1.5:80".parse().unwrap(), "192.168.1.5:80");
    assert!(lan.host_ok("192.168.1.5") && lan.host_ok("192.168.1.5:80"));
    assert!(!lan.host_ok("192.168.1.6") && !lan.host_ok("evil.example"));
    let named = Access::new("127.0.0.1:3000".parse().unwrap(), "MyBox.lan:3000");
    assert!(named.host_ok("mybox.lan:3000") && named.host_ok("127.0.0.1:3000"));
    assert!(!named.host_ok("10.0.0.1:3000") && !named.host_ok("[::1]:3000x") && !named.host_ok(":3000"));

    for loopback in ["127.0.0.1:8080", "[::1]:8080"] {
        assert_eq!(bind_warning(loopback.parse().unwrap()), None, "{loopback}");
    }
    for open in ["0.0.0.0:8080", "192.168.1.5:8080", "[::]:8080"] {
        let w = bind_warning(open.parse().unwrap()).unwrap();
        assert!(w.contains("other machines") && !w.contains('\n'), "{w}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_demonstration_during_a_job_is_recorded_at_once_and_used() {
    let dir = tempfile::tempdir().unwrap();
    // MCMC long enough (a second or more) that the two requests below land while it runs.
    let mut settings = small();
    settings.birl.burn_in = 5_000;
    settings.birl.steps = 5_000;
    let session = Session::create_maze(dir.path(), &MazeLayout::original(), 1.0, -1.0, 0.0, settings, 5).unwrap();
    let start = session.maze().unwrap().start_state();
    let st = AppState::new(session);
    let (s, _) = json(&st, "POST", "/api/propose", None).await;
    assert_eq!(s, StatusCode::ACCEPTED);
    let v = wait_idle(&st).await;
    let env = v["proposal"]["env"].as_str().unwrap().to_string();
    let walk = |n: usize| {
        let steps = vec![format!("[{start}, 0]"); n].join(",");
        format!(r#"{{"env": "{env}", "steps": [{steps}], "end": {start}}}"#)
    };
    let (s, v) = json(&st, "POST", "/api/demonstrations", Some(walk(1))).await;
    assert_eq!((s, v["job"]["state"].as_str()), (StatusCode::ACCEPTED, Some("running")), "{v}");
    // The second one is recorded while the job for the first is still running (the session lock is not held
    // through inference): round 2 has not been proposed yet when it has been recorded.
    let (s, v) = json(&st, "POST", "/api/demonstrations", Some(walk(2))).await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    let (_, v) = json(&st, "GET", "/api/state", None).await;
    assert_eq!((v["n_demos"].as_u64(), v["history"].as_array().map(Vec::len)), (Some(2), Some(1)), "{v}");
    assert_eq!(v["job"]["state"], "running");
    // The run that started with one demonstration wrote nothing; the next one used both.
    let v = wait_idle(&st).await;
    assert_eq!(v["history"].as_array().unwrap().len(), 2, "one proposal after the two demonstrations: {v}");
    assert_eq!(v["proposal"]["round"], 2);
    assert_eq!(v["proposal"]["n_demos"], 2);
    assert_eq!(v["job"]["state"], "idle");
}
