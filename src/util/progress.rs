//! Progress of long computations, for a front end that shows it (the `cfm` commands' terminal
//! spinner): the library names each stage as it enters it ([`stage`]); a front end installs
//! one process-wide sink ([`set_sink`]) that receives the names. Without a sink, [`stage`]
//! costs one atomic load. The names are plain words for people ("eigenbases", "ZoomOut on the
//! samples"), not a stable interface.

use std::sync::OnceLock;

type Sink = Box<dyn Fn(&str) + Send + Sync>;

static SINK: OnceLock<Sink> = OnceLock::new();

/// Installs the sink that receives every stage name; `false` (and nothing changes) when one
/// is installed already.
pub fn set_sink(sink: impl Fn(&str) + Send + Sync + 'static) -> bool {
    SINK.set(Box::new(sink)).is_ok()
}

/// Reports that the computation enters the stage `name`.
pub fn stage(name: &str) {
    if let Some(s) = SINK.get() {
        s(name);
    }
}
