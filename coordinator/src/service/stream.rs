//! The SubmitJob stream: a job's state forwarded to one client, coalesced.

use std::time::Duration;

use grasp_proto::v1;
use tokio::sync::{mpsc, watch};
use tonic::Status;

/// Finished jobs kept for GetJob (their results count against the memory limit until dropped).
use super::*;

/// The least time between two progress events on one stream.
pub const PROGRESS_INTERVAL: Duration = Duration::from_millis(250);

pub(super) fn event(job_id: &str, event: v1::job_event::Event) -> v1::JobEvent {
    v1::JobEvent {
        job_id: job_id.to_owned(),
        event: Some(event),
    }
}

/// Forward a job's state to one SubmitJob stream: progress at most every
/// [`PROGRESS_INTERVAL`], then the final progress and the result or error. Ends early if the
/// client goes away (the job goes on; GetJob still answers).
pub(super) async fn forward(
    job_id: String,
    mut view: watch::Receiver<JobView>,
    sender: mpsc::Sender<Result<v1::JobEvent, Status>>,
) {
    let mut last_sent = None;
    loop {
        let current = view.borrow_and_update().clone();
        if last_sent != Some(current.progress) || current.state != v1::JobState::Running {
            let progress = event(&job_id, v1::job_event::Event::Progress(current.progress));
            if sender.send(Ok(progress)).await.is_err() {
                return;
            }
            last_sent = Some(current.progress);
        }
        if current.state != v1::JobState::Running {
            let last = match current.result {
                Some(result) => v1::job_event::Event::Result((*result).clone()),
                None => v1::job_event::Event::Error(current.error),
            };
            let _ = sender.send(Ok(event(&job_id, last))).await;
            return;
        }
        // Coalesce: no more than one progress event per interval, but the end goes out at
        // once.
        let ended = view.wait_for(|v| v.state != v1::JobState::Running);
        match tokio::time::timeout(PROGRESS_INTERVAL, ended).await {
            Ok(Ok(_)) => continue,
            // The job is gone from the table: nothing more will come.
            Ok(Err(_)) => return,
            Err(_) => {}
        }
        if view.borrow().progress != current.progress {
            continue;
        }
        // Nothing new: wait for the next change (the job's entry keeps a sender while the
        // job is known).
        if view.changed().await.is_err() {
            return;
        }
    }
}
