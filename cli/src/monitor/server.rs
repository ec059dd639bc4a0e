//! The monitor's HTTP server: axum on a current-thread tokio runtime of its own, on a thread
//! of its own (never the real-time one, never the recorder's). Routes:
//!
//! | route | what |
//! | --- | --- |
//! | `/` | the live page (`page.html`, embedded in the binary: no CDN, no build step) |
//! | `/metrics` | Prometheus text format ([`super::metrics`]) |
//! | `/api/summary` | the summary so far; summary.json once the run has ended |
//! | `/api/events` | server-sent events for the page: `history`, `point`, `status`, `end` |
//!
//! Every handler holds the state's lock only to copy or render (microseconds); a client that
//! reads slowly or not at all holds its own connection, nothing else.

use super::state::{Event, State};
use axum::extract::State as Extract;
use axum::http::header;
use axum::response::sse::{self, KeepAlive, Sse};
use axum::response::{Html, IntoResponse};
use axum::routing::get;
use axum::Router;
use futures_util::stream::{self, Stream};
use std::collections::VecDeque;
use std::convert::Infallible;
use std::sync::{Arc, Mutex, MutexGuard};
use tokio::sync::broadcast;

/// The page, embedded at build time.
const PAGE: &str = include_str!("page.html");

/// What the handlers share.
#[derive(Clone)]
pub struct App {
    pub state: Arc<Mutex<State>>,
    pub events: broadcast::Sender<Event>,
}

impl App {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic elsewhere while holding the lock leaves a picture still worth showing.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The router of the monitor.
pub fn router(app: App) -> Router {
    Router::new()
        .route("/", get(|| async { Html(PAGE) }))
        .route("/metrics", get(metrics))
        .route("/api/summary", get(summary))
        .route("/api/events", get(events))
        .with_state(app)
}

async fn metrics(Extract(app): Extract<App>) -> impl IntoResponse {
    let mut text = String::with_capacity(16 * 1024);
    super::metrics::render(&app.lock(), &mut text);
    ([(header::CONTENT_TYPE, super::metrics::CONTENT_TYPE)], text)
}

async fn summary(Extract(app): Extract<App>) -> impl IntoResponse {
    let body = app.lock().summary_json().to_string();
    ([(header::CONTENT_TYPE, "application/json")], body)
}

fn to_sse(e: &Event) -> sse::Event {
    sse::Event::default().event(e.name).data(&*e.data)
}

/// The history first, then every event as it comes, until the run's `end`. Subscribing under
/// the state's lock (the monitor thread broadcasts under it too) leaves no gap and no repeat
/// between the history and the live events. A client too slow for the broadcast's buffer
/// (it lagged) is sent the history again, taken and subscribed anew the same way: the page
/// replaces its series with it, so it never shows a gap.
async fn events(
    Extract(app): Extract<App>,
) -> Sse<impl Stream<Item = Result<sse::Event, Infallible>>> {
    let (pending, rx) = resubscribe(&app);
    let live = stream::unfold(
        (app, rx, pending, false),
        |(app, mut rx, mut pending, mut done)| async move {
            loop {
                if let Some(e) = pending.pop_front() {
                    done |= e.is_end();
                    return Some((Ok(to_sse(&e)), (app, rx, pending, done)));
                }
                if done {
                    return None;
                }
                match rx.recv().await {
                    Ok(e) => pending.push_back(e),
                    Err(broadcast::error::RecvError::Lagged(_)) => {
                        (pending, rx) = resubscribe(&app);
                    }
                    Err(broadcast::error::RecvError::Closed) => return None,
                }
            }
        },
    );
    Sse::new(live).keep_alive(KeepAlive::default())
}

/// The history (series, status, and the end if the run has ended) and a new subscription to
/// the events after it, both under the state's lock.
fn resubscribe(app: &App) -> (VecDeque<Event>, broadcast::Receiver<Event>) {
    let st = app.lock();
    (st.history().into(), app.events.subscribe())
}

/// Serves `app` on `listener` until `stop` resolves (the runtime then drops every connection).
pub async fn serve(
    listener: std::net::TcpListener,
    app: App,
    stop: tokio::sync::oneshot::Receiver<()>,
) -> std::io::Result<()> {
    let listener = tokio::net::TcpListener::from_std(listener)?;
    tokio::select! {
        r = std::future::IntoFuture::into_future(axum::serve(listener, router(app))) => r,
        _ = stop => Ok(()),
    }
}
