//! Background work, one type for all of it. A [`Control`] is what running work sees: a
//! cancel token and a counter of what it has done (with an optional callback, for a
//! progress bar). A [`Job`] runs a closure on its own thread with a `Control` and
//! hands back its result once; a [`Slot`] holds the latest job of one kind, so that
//! the latest request wins (starting a job cancels the one before, whose result is
//! dropped). [`ctrl_c`] is the process's Ctrl-C as a cancel token, and
//! [`side_by_side`] runs many pieces of work on a fixed number of workers.
//!
//! The batch CLI (`log`, `train`) and the terminal app (loading a source, the noise
//! estimate, a forecast, a summary, a recording) all run on these.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, TryRecvError};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

/// A cancel token, shared by the work and whoever may stop it.
#[derive(Clone, Debug, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    pub fn new() -> Self {
        Cancel::default()
    }

    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// The machine's cores (1 when unknown): the default number of workers.
pub fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// The workers of a job: `arg`, or the machine's cores.
pub fn workers(arg: Option<usize>) -> usize {
    arg.unwrap_or_else(cores)
}

/// Ctrl-C as a cancel token: the first call installs the process's handler, which
/// cancels the token (the batch CLI stops cleanly, keeps what it has written and exits
/// with 130). `None` when another handler was installed first.
pub fn ctrl_c() -> Option<&'static Cancel> {
    static TOKEN: OnceLock<Option<Cancel>> = OnceLock::new();
    TOKEN
        .get_or_init(|| {
            let token = Cancel::new();
            let t = token.clone();
            ctrlc::set_handler(move || t.cancel()).ok().map(|_| token)
        })
        .as_ref()
}

/// What running work sees: whether to stop, and where to count what it has done.
#[derive(Clone, Default)]
pub struct Control {
    cancel: Cancel,
    done: Arc<AtomicUsize>,
    on_progress: Option<Arc<dyn Fn(usize) + Send + Sync>>,
}

impl Control {
    /// A control stopped by `cancel`.
    pub fn new(cancel: Cancel) -> Self {
        Control { cancel, ..Default::default() }
    }

    /// The same control, calling `f(done)` each time work is counted.
    pub fn with_progress(self, f: impl Fn(usize) + Send + Sync + 'static) -> Self {
        Control { on_progress: Some(Arc::new(f)), ..self }
    }

    pub fn is_cancelled(&self) -> bool {
        self.cancel.is_cancelled()
    }

    pub fn cancel(&self) {
        self.cancel.cancel();
    }

    /// Counts `n` more units of work done.
    pub fn add_done(&self, n: usize) {
        let done = self.done.fetch_add(n, Ordering::SeqCst) + n;
        if let Some(f) = &self.on_progress {
            f(done);
        }
    }

    /// The units of work done so far.
    pub fn done(&self) -> usize {
        self.done.load(Ordering::SeqCst)
    }
}

/// Work running on its own thread; its result comes once.
pub struct Job<T> {
    control: Control,
    rx: Receiver<T>,
}

/// Called when a job's result has come (or its work died): the terminal app's loop
/// sleeps on one channel of input and results, and this puts a wake-up on it.
pub type Waker = Arc<dyn Fn() + Send + Sync>;

impl<T: Send + 'static> Job<T> {
    /// Starts `work` on a new thread.
    pub fn spawn(work: impl FnOnce(&Control) -> T + Send + 'static) -> Self {
        Self::spawn_waking(work, None)
    }

    /// Starts `work` on a new thread, calling `waker` once it has ended.
    pub fn spawn_waking(work: impl FnOnce(&Control) -> T + Send + 'static, waker: Option<Waker>) -> Self {
        let control = Control::default();
        let (tx, rx) = channel();
        let c = control.clone();
        std::thread::spawn(move || {
            /// Wakes on the way out, a panic included.
            struct WakeOnDrop(Option<Waker>);
            impl Drop for WakeOnDrop {
                fn drop(&mut self) {
                    if let Some(w) = &self.0 {
                        w();
                    }
                }
            }
            let _wake = WakeOnDrop(waker);
            // The receiver is gone when the job was replaced: nobody wants the result.
            let _ = tx.send(work(&c));
        });
        Job { control, rx }
    }
}

impl<T> Job<T> {
    /// The result when it has come; `Err(true)` while running, `Err(false)` when the
    /// work died without one (a panic).
    fn try_result(&self) -> Result<T, bool> {
        match self.rx.try_recv() {
            Ok(r) => Ok(r),
            Err(TryRecvError::Empty) => Err(true),
            Err(TryRecvError::Disconnected) => Err(false),
        }
    }
}

/// Work waiting for the running job of its kind to stop.
struct Pending<T> {
    what: String,
    total: usize,
    work: Box<dyn FnOnce(&Control) -> T + Send>,
}

/// The latest job of one kind, with what it is and how much work it has in all: at
/// most one running and one pending. A new request while one runs cancels it and
/// waits as the pending one (replacing any pending before it, which never starts), so
/// that requests in quick succession (a key held down) start no thread each; the
/// running job's result is dropped when a pending one follows it.
pub struct Slot<T> {
    job: Option<Job<T>>,
    what: String,
    total: usize,
    pending: Option<Pending<T>>,
    waker: Option<Waker>,
}

impl<T> Default for Slot<T> {
    fn default() -> Self {
        Slot { job: None, what: String::new(), total: 0, pending: None, waker: None }
    }
}

impl<T: Send + 'static> Slot<T> {
    /// Asks for `work` (`what`, `total` units): started now when the slot is free, else
    /// after the running job, which is cancelled and whose result will not be seen.
    pub fn start(&mut self, what: &str, total: usize, work: impl FnOnce(&Control) -> T + Send + 'static) {
        let pending = Pending { what: what.into(), total, work: Box::new(work) };
        match &self.job {
            Some(running) => {
                running.control.cancel();
                self.pending = Some(pending);
            }
            None => self.spawn(pending),
        }
    }

    fn spawn(&mut self, p: Pending<T>) {
        self.job = Some(Job::spawn_waking(p.work, self.waker.clone()));
        self.what = p.what;
        self.total = p.total;
    }

    /// The running job has ended (with a result or without): the pending one starts,
    /// and the result counts only when none was pending.
    fn ended(&mut self, result: Option<T>) -> Option<T> {
        self.job = None;
        match self.pending.take() {
            Some(p) => {
                self.spawn(p);
                None
            }
            None => result,
        }
    }

    /// The latest job's result, once, when it has come. A job that died without one
    /// (a panic) frees the slot and gives `None`.
    pub fn poll(&mut self) -> Option<T> {
        let job = self.job.as_ref()?;
        match job.try_result() {
            Ok(r) => self.ended(Some(r)),
            Err(true) => None,
            Err(false) => self.ended(None),
        }
    }

    /// Waits up to `timeout` for the latest job's result (through a pending one).
    pub fn wait(&mut self, timeout: Duration) -> Option<T> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let job = self.job.as_ref()?;
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let result = match job.rx.recv_timeout(left) {
                Ok(r) => Some(r),
                Err(RecvTimeoutError::Timeout) => return None,
                Err(RecvTimeoutError::Disconnected) => None,
            };
            let pending = self.pending.is_some();
            let r = self.ended(result);
            if !pending {
                return r;
            }
        }
    }
}

impl<T> Slot<T> {
    /// Calls `waker` each time one of this slot's jobs ends.
    pub fn set_waker(&mut self, waker: Waker) {
        self.waker = Some(waker);
    }

    /// Forgets the running and the pending job (the running one is cancelled and its
    /// result never seen); the waker stays.
    pub fn clear(&mut self) {
        self.cancel();
        self.job = None;
    }

    /// Whether a job is running or waiting.
    pub fn busy(&self) -> bool {
        self.job.is_some() || self.pending.is_some()
    }

    /// Tells the running job to stop (it reports what it did) and drops the pending one.
    pub fn cancel(&mut self) {
        self.pending = None;
        if let Some(j) = &self.job {
            j.control.cancel();
        }
    }

    /// `(what, done, total)` of the latest job (a pending one has done nothing yet).
    pub fn progress(&self) -> Option<(&str, usize, usize)> {
        if let Some(p) = &self.pending {
            return Some((p.what.as_str(), 0, p.total));
        }
        self.job.as_ref().map(|j| (self.what.as_str(), j.control.done(), self.total))
    }
}

/// Runs `work(i)` for every `i` in `0..n` on up to `workers` threads, each taking the
/// next item when done with one; the results come in item order.
pub fn side_by_side<R: Send>(n: usize, workers: usize, work: impl Fn(usize) -> R + Sync) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<R>>> = (0..n).map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..workers.clamp(1, n.max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n {
                    break;
                }
                let r = work(i);
                *results[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
            });
        }
    });
    results.into_iter().map(|m| m.into_inner().unwrap_or_else(|e| e.into_inner()).expect("every item ran")).collect()
}

/// A progress bar on stderr with `template`, drawn only when stderr is a terminal (a
/// log file or a pipe gets none): `train`, `eval` and `report` show theirs this way.
pub fn progress_bar(len: u64, template: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar.set_style(indicatif::ProgressStyle::with_template(template).expect("valid template"));
    bar
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latest_request_wins_and_the_one_before_is_cancelled() {
        let mut slot: Slot<&'static str> = Slot::default();
        let (seen_tx, seen_rx) = channel();
        slot.start("slow", 1, move |c| {
            while !c.is_cancelled() {
                std::thread::sleep(Duration::from_millis(1));
            }
            seen_tx.send(()).unwrap();
            "slow"
        });
        slot.start("fast", 3, |c| {
            c.add_done(3);
            "fast"
        });
        // The first job saw its cancel; only the second's result comes.
        seen_rx.recv_timeout(Duration::from_secs(10)).expect("the replaced job is told to stop");
        assert_eq!(slot.wait(Duration::from_secs(10)), Some("fast"));
        assert!(!slot.busy() && slot.poll().is_none());
    }

    #[test]
    fn requests_in_quick_succession_start_one_thread_and_one_pending() {
        // A key held down: 50 requests while the first job runs start 2 threads (the
        // running one and the last pending one), and the last request's result comes.
        let started = Arc::new(AtomicUsize::new(0));
        let mut slot: Slot<usize> = Slot::default();
        for i in 0..50 {
            let s = started.clone();
            slot.start("forecast", 1, move |c| {
                s.fetch_add(1, Ordering::SeqCst);
                let t0 = std::time::Instant::now();
                while !c.is_cancelled() && t0.elapsed() < Duration::from_millis(50) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                i
            });
            assert!(slot.busy());
        }
        assert_eq!(slot.progress(), Some(("forecast", 0, 1)), "the pending job has done nothing yet");
        assert_eq!(slot.wait(Duration::from_secs(10)), Some(49));
        assert_eq!(started.load(Ordering::SeqCst), 2);
        assert!(!slot.busy() && slot.poll().is_none());
    }

    #[test]
    fn a_slot_wakes_its_waker_when_a_job_ends() {
        let (tx, rx) = channel();
        let mut slot: Slot<u8> = Slot::default();
        slot.set_waker(Arc::new(move || {
            let _ = tx.send(());
        }));
        slot.start("one", 1, |_| 7);
        rx.recv_timeout(Duration::from_secs(10)).expect("woken by the result");
        assert_eq!(slot.poll(), Some(7));
        slot.start("dies", 1, |_| panic!("a job that dies"));
        rx.recv_timeout(Duration::from_secs(10)).expect("woken by a job that died too");
    }

    #[test]
    fn progress_cancel_and_a_job_that_dies() {
        let mut slot: Slot<usize> = Slot::default();
        slot.start("count", 10, |c| {
            c.add_done(4);
            while !c.is_cancelled() {
                std::thread::sleep(Duration::from_millis(1));
            }
            c.done()
        });
        while slot.progress().unwrap().1 < 4 {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(slot.progress(), Some(("count", 4, 10)));
        slot.cancel();
        assert_eq!(slot.wait(Duration::from_secs(10)), Some(4));
        slot.start("dies", 1, |_| panic!("a job that dies"));
        assert_eq!(slot.wait(Duration::from_secs(10)), None);
        assert!(!slot.busy(), "a job that died frees its slot");
    }

    #[test]
    fn side_by_side_keeps_item_order_and_progress_calls_back() {
        let seen = Arc::new(AtomicUsize::new(0));
        let s = seen.clone();
        // The most the callback saw: calls from several threads may arrive out of order,
        // so the last call can carry 6; the one that counted the 7th unit carries 7.
        let c = Control::default().with_progress(move |d| {
            s.fetch_max(d, Ordering::SeqCst);
        });
        let out = side_by_side(7, 3, |i| {
            c.add_done(1);
            i * i
        });
        assert_eq!(out, vec![0, 1, 4, 9, 16, 25, 36]);
        assert_eq!((c.done(), seen.load(Ordering::SeqCst)), (7, 7));
    }
}
