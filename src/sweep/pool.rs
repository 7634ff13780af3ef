//! The local pool: `workers` threads take the sweep's pending tasks in index order, each
//! running one at a time through `run` (the command runs each task in a child process, so a
//! crash or an abort takes only that task down), and report to the caller's thread, which
//! alone draws progress. A task that fails does not stop the others; a stop request
//! (Ctrl-C) stops the workers from taking new tasks, and those running finish.
//!
//! Invariants: every pending task is started at most once; with no stop request every one
//! is started; events arrive in the order they happen, one `Started` before one `Finished`
//! per task.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

/// What a worker says.
#[derive(Clone, Debug, PartialEq)]
pub enum Event<R> {
    Started {
        worker: usize,
        index: usize,
    },
    Finished {
        worker: usize,
        index: usize,
        outcome: R,
    },
}

/// Runs `run(worker, index)` for every index of `pending` on `workers` threads, handing
/// each event to `on_event` on the calling thread. Returns the indices never started
/// (non-empty only after a stop request).
pub fn run_pool<R: Send>(
    pending: &[usize],
    workers: usize,
    stop: &AtomicBool,
    run: &(dyn Fn(usize, usize) -> R + Sync),
    on_event: &mut dyn FnMut(Event<R>),
) -> Vec<usize> {
    let queue = Mutex::new(pending.iter().copied());
    let (tx, rx) = mpsc::channel();
    std::thread::scope(|scope| {
        for worker in 0..workers.max(1) {
            let (tx, queue) = (tx.clone(), &queue);
            std::thread::Builder::new()
                .name(format!("gaze-sweep-{worker}"))
                .spawn_scoped(scope, move || {
                    loop {
                        if stop.load(Ordering::SeqCst) {
                            return;
                        }
                        let next = queue.lock().unwrap_or_else(|p| p.into_inner()).next();
                        let Some(index) = next else { return };
                        if tx.send(Event::Started { worker, index }).is_err() {
                            return;
                        }
                        let outcome = run(worker, index);
                        if tx
                            .send(Event::Finished {
                                worker,
                                index,
                                outcome,
                            })
                            .is_err()
                        {
                            return;
                        }
                    }
                })
                .expect("a worker thread starts");
        }
        drop(tx);
        for event in rx {
            on_event(event);
        }
    });
    queue
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn every_task_runs_once_and_a_failure_stops_nothing() {
        let pending: Vec<usize> = (0..50).filter(|i| i % 7 != 3).collect();
        let stop = AtomicBool::new(false);
        let run = |_w: usize, i: usize| -> Result<usize, String> {
            std::thread::sleep(std::time::Duration::from_micros(200));
            if i.is_multiple_of(5) {
                Err(format!("task {i} failed"))
            } else {
                Ok(i * 2)
            }
        };
        let mut finished = BTreeMap::new();
        let mut started = Vec::new();
        let mut workers = std::collections::BTreeSet::new();
        let left = run_pool(&pending, 3, &stop, &run, &mut |e| match e {
            Event::Started { worker, index } => {
                workers.insert(worker);
                started.push(index);
            }
            Event::Finished { index, outcome, .. } => {
                assert!(started.contains(&index), "finished before started: {index}");
                assert!(finished.insert(index, outcome).is_none(), "twice: {index}");
            }
        });
        assert!(left.is_empty());
        assert_eq!(finished.keys().copied().collect::<Vec<_>>(), pending);
        assert_eq!(finished[&15], Err("task 15 failed".to_string()));
        assert_eq!(finished[&11], Ok(22));
        assert!(workers.len() > 1, "the work was shared: {workers:?}");
    }

    #[test]
    fn a_stop_request_starts_nothing_new_and_lets_the_running_finish() {
        let pending: Vec<usize> = (0..20).collect();
        let stop = AtomicBool::new(false);
        let run = |_w: usize, i: usize| {
            if i == 3 {
                stop.store(true, Ordering::SeqCst);
            }
            i
        };
        let mut finished = Vec::new();
        let left = run_pool(&pending, 2, &stop, &run, &mut |e| {
            if let Event::Finished { index, .. } = e {
                finished.push(index);
            }
        });
        finished.sort();
        assert!(finished.contains(&3), "the running task finished");
        assert!(finished.len() < 20 && finished.len() >= 4, "{finished:?}");
        let mut all: Vec<usize> = finished.iter().chain(&left).copied().collect();
        all.sort();
        assert_eq!(all, pending, "every task either ran or is left");
    }
}
