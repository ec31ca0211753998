//! Running the engine from Python so that it can be stopped: the work runs on a thread of its
//! own with the GIL released while the calling thread looks at Python's signals every 50 ms
//! (Ctrl-C in a notebook or a terminal, SIGTERM with a handler), and a progress callback that
//! returns False or raises stops it too. A stopped run returns no result, and through a
//! coordinator its job is cancelled.

use std::sync::Mutex;
use std::time::Duration;

use grasp_core::plan::{Progress, Stop};
use pyo3::prelude::*;

use crate::Stopped;

/// How often the calling thread looks at Python's signals while the engine works.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Why a run was stopped before its end.
enum StopCause {
    /// A signal handler raised (KeyboardInterrupt for Ctrl-C).
    Signal(PyErr),
    /// The progress callback raised.
    Raised(PyErr),
    /// The progress callback returned False.
    Declined(Progress),
}

/// A run's stop request and what made it, shared by the signal watch, the progress callback
/// and the engine.
pub struct Interruption {
    stop: Stop,
    cause: Mutex<Option<StopCause>>,
}

impl Interruption {
    pub fn new() -> Interruption {
        Interruption {
            stop: Stop::default(),
            cause: Mutex::new(None),
        }
    }

    /// What the engine asks.
    pub fn stop(&self) -> &Stop {
        &self.stop
    }

    fn stop_because(&self, cause: StopCause) {
        let mut kept = self.cause.lock().unwrap_or_else(|e| e.into_inner());
        // The first cause is the one raised.
        kept.get_or_insert(cause);
        self.stop.request();
    }

    /// The exception a stopped run raises: the signal's or the callback's own, or
    /// [`Stopped`] for a callback that returned False; `None` if nothing stopped it.
    pub fn raised(&self, what: &str) -> Option<PyErr> {
        let cause = self
            .cause
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()?;
        Some(match cause {
            StopCause::Signal(error) | StopCause::Raised(error) => error,
            StopCause::Declined(p) => Stopped::new_err(format!(
                "{what} stopped: the progress callback returned False at {} of {}",
                p.evaluated, p.total
            )),
        })
    }

    /// Run `work` on a thread of its own with the GIL released, looking at Python's signals
    /// until it returns; a signal's exception requests the stop (the work then ends soon,
    /// with whatever it returns when stopped).
    pub fn run<T: Send>(&self, py: Python<'_>, work: impl FnOnce() -> T + Send) -> T {
        py.detach(|| {
            std::thread::scope(|scope| {
                let (done, finished) = std::sync::mpsc::channel::<()>();
                let worker = scope.spawn(move || {
                    let value = work();
                    let _ = done.send(());
                    value
                });
                while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) =
                    finished.recv_timeout(SIGNAL_POLL)
                {
                    if self.stop.is_requested() {
                        continue;
                    }
                    if let Err(error) = Python::attach(|py| py.check_signals()) {
                        self.stop_because(StopCause::Signal(error));
                    }
                }
                match worker.join() {
                    Ok(value) => value,
                    Err(panic) => std::panic::resume_unwind(panic),
                }
            })
        })
    }
}

/// A Python callable told each progress step, from whichever thread reports it. It returning
/// False, or raising, stops the run (the first such answer is the one raised). A run that ends
/// short of its total (a search that stops early) tells it a last step with its total lowered to
/// what it used, so that a progress bar completes.
pub struct ProgressCallback<'a> {
    callable: Option<Py<PyAny>>,
    interruption: &'a Interruption,
    last: Mutex<Option<Progress>>,
}

impl<'a> ProgressCallback<'a> {
    pub fn new(callable: Option<Py<PyAny>>, interruption: &'a Interruption) -> Self {
        ProgressCallback {
            callable,
            interruption,
            last: Mutex::new(None),
        }
    }

    pub fn call(&self, p: Progress) {
        *self.last.lock().unwrap_or_else(|e| e.into_inner()) = Some(p);
        let Some(callable) = &self.callable else {
            return;
        };
        if self.interruption.stop.is_requested() {
            return;
        }
        Python::attach(|py| match callable.call1(py, (p.evaluated, p.total)) {
            Ok(answer) if answer.bind(py).is(pyo3::types::PyBool::new(py, false)) => {
                self.interruption.stop_because(StopCause::Declined(p));
            }
            Ok(_) => {}
            Err(error) => self.interruption.stop_because(StopCause::Raised(error)),
        });
    }

    /// After a run that completed: the last step, if the run ended short of its total.
    pub fn complete(&self, py: Python<'_>) -> PyResult<()> {
        let last = *self.last.lock().unwrap_or_else(|e| e.into_inner());
        let (Some(callable), Some(p)) = (&self.callable, last) else {
            return Ok(());
        };
        if p.evaluated < p.total {
            callable.call1(py, (p.evaluated, p.evaluated))?;
        }
        Ok(())
    }
}
