//! What `cfm match`, `cfm spectrum` and `cfm experiment` show while they compute: a spinner on
//! stderr with the stage the library reports ([`cfm::util::progress`]) and the time so far,
//! only when stderr is a terminal and `--quiet` is not given; standard output is untouched.
//! The experiments' progress lines ([`line`]) go above the spinner on a terminal, to stderr
//! as plain lines otherwise, and nowhere with `--quiet`.

use std::io::IsTerminal;
use std::sync::OnceLock;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

static BAR: OnceLock<Option<ProgressBar>> = OnceLock::new();
static QUIET: OnceLock<bool> = OnceLock::new();

/// Starts the spinner for the command `what` (once per process); ends when [`Spinner`] is
/// dropped.
pub fn start(what: &str, quiet: bool) -> Spinner {
    let _ = QUIET.set(quiet);
    let bar = BAR.get_or_init(|| {
        if quiet || !std::io::stderr().is_terminal() {
            return None;
        }
        let bar = ProgressBar::new_spinner();
        let style = ProgressStyle::with_template("{spinner} {prefix}: {msg} ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_spinner());
        bar.set_style(style);
        bar.set_prefix(what.to_owned());
        bar.set_message("starting");
        bar.enable_steady_tick(Duration::from_millis(120));
        let b = bar.clone();
        cfm::util::progress::set_sink(move |stage| b.set_message(stage.to_owned()));
        Some(bar)
    });
    Spinner(bar.clone())
}

/// The running spinner (cleared when dropped).
pub struct Spinner(Option<ProgressBar>);

impl Spinner {
    /// Shows `stage` (a step of the command itself, e.g. "reading the meshes").
    pub fn stage(&self, stage: &str) {
        if let Some(b) = &self.0 {
            b.set_message(stage.to_owned());
        }
    }
}

impl Drop for Spinner {
    fn drop(&mut self) {
        if let Some(b) = &self.0 {
            b.finish_and_clear();
        }
    }
}

/// A progress line of a long command: above the spinner, on stderr, or nowhere (`--quiet`).
pub fn line(text: &str) {
    if QUIET.get().copied().unwrap_or(false) {
        return;
    }
    match BAR.get() {
        Some(Some(b)) => b.println(text),
        _ => eprintln!("{text}"),
    }
}
