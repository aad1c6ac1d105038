//! The paper's experiments (Eynard et al. 3DV 2016), reproducible from the command line:
//! Fig. 3 ([`fig3`], `cfm experiment fig3`) and Figs. 5–7 with SHOT inputs ([`shot_figs`],
//! `cfm experiment report`), with their SVG plots ([`plots`]).

pub mod fig3;
#[cfg(feature = "plots")]
pub mod plots;
pub mod shot_figs;
