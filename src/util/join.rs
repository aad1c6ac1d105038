//! Two cancellable jobs on two threads, stopped together.

use std::sync::atomic::{AtomicBool, Ordering};

/// Runs `first` on this thread and `second` on a scoped thread and returns both results
/// (`None` for `second` if its thread panicked). `first` is given a poll that is true once the
/// caller's `cancel` has fired; `second` a poll of a shared flag that is raised when `cancel`
/// fires during `first` or when `first`'s result `gave_up`, so that neither job outlives the
/// other's failure or the caller's cancellation.
pub(crate) fn join_cancellable<A, B: Send>(
    cancel: &dyn Fn() -> bool,
    first: impl FnOnce(&dyn Fn() -> bool) -> A,
    second: impl FnOnce(&dyn Fn() -> bool) -> B + Send,
    gave_up: impl Fn(&A) -> bool,
) -> (A, Option<B>) {
    let flag = AtomicBool::new(false);
    let poll = || flag.load(Ordering::Relaxed);
    std::thread::scope(|s| {
        let h = s.spawn(|| second(&poll));
        let a = first(&|| {
            let c = cancel();
            if c {
                flag.store(true, Ordering::Relaxed);
            }
            c || poll()
        });
        if gave_up(&a) {
            flag.store(true, Ordering::Relaxed);
        }
        (a, h.join().ok())
    })
}

/// Runs `first` on this thread and `second` on a scoped thread and returns both results; a
/// panic in `second` is resumed here.
pub(crate) fn join<A, B: Send>(
    first: impl FnOnce() -> A,
    second: impl FnOnce() -> B + Send,
) -> (A, B) {
    std::thread::scope(|s| {
        let h = s.spawn(second);
        let a = first();
        (a, h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
    })
}
