//! `balloon analyze` and `balloon bifurcation` on the dynamics analysis
//! ([`balloon_analysis`]: the Lyapunov exponent, the 0-1 test, the
//! classification, re-exported here): [`report`] writes what `balloon analyze`
//! leaves on disk, [`bifurcation`] analyses a scene over a key's values and
//! draws the diagram.

pub use balloon_analysis::*;

pub mod bifurcation;
pub mod report;
