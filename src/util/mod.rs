//! Foundations shared by every layer: a seeded random generator, two-thread joins and the
//! default of an optional cancel poll.

pub(crate) mod join;
pub mod rng;

/// The poll that never cancels: the default of an optional `cancel: Option<&dyn Fn() -> bool>`.
fn never() -> bool {
    false
}

/// `cancel`, or a poll that never says so when there is none.
pub(crate) fn cancel_or_never(cancel: Option<&dyn Fn() -> bool>) -> &dyn Fn() -> bool {
    cancel.unwrap_or(&never)
}
