//! A submit stream: a job's state forwarded to one client, coalesced, in the messages of the
//! API version that submitted it ([`Render`]).

use std::time::Duration;

use grasp_core::plan::Progress;
use tokio::sync::{mpsc, watch};
use tonic::Status;

use super::JobState;

/// The least time between two progress events on one stream.
pub const PROGRESS_INTERVAL: Duration = Duration::from_millis(250);

/// How one API version spells a job's events.
pub(crate) trait Render: Send + 'static {
    type Event: Send + 'static;
    fn progress(&self, job_id: &str, progress: Progress) -> Self::Event;
    /// The last event of an ended job: its result or why it has none.
    fn end(&self, job_id: &str, state: &JobState) -> Self::Event;
}

/// Forward a job's state to one stream: progress at most every [`PROGRESS_INTERVAL`], then
/// the final progress and the result or error. Ends early if the client goes away (the job
/// goes on; GetJob still answers).
pub(super) async fn forward<R: Render>(
    render: R,
    job_id: String,
    mut view: watch::Receiver<JobState>,
    sender: mpsc::Sender<Result<R::Event, Status>>,
) {
    let mut last_sent = None;
    loop {
        let current = view.borrow_and_update().clone();
        let progress = current.progress();
        if last_sent != Some(progress) || current.is_over() {
            if sender
                .send(Ok(render.progress(&job_id, progress)))
                .await
                .is_err()
            {
                return;
            }
            last_sent = Some(progress);
        }
        if current.is_over() {
            let _ = sender.send(Ok(render.end(&job_id, &current))).await;
            return;
        }
        // Coalesce: no more than one progress event per interval, but the end goes out at
        // once.
        let ended = view.wait_for(JobState::is_over);
        match tokio::time::timeout(PROGRESS_INTERVAL, ended).await {
            Ok(Ok(_)) => continue,
            // The job is gone from the table: nothing more will come.
            Ok(Err(_)) => return,
            Err(_) => {}
        }
        if view.borrow().progress() != progress {
            continue;
        }
        // Nothing new: wait for the next change (the job's entry keeps a sender while the
        // job is known).
        if view.changed().await.is_err() {
            return;
        }
    }
}
