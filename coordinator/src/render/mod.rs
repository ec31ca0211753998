//! Every drawing the system makes, as SVG text: a small SVG writer in part coordinates, a
//! chart engine, and the figures built on them.

pub mod bench;
pub mod chart;
pub mod motion;
pub mod part;
pub mod svg;
pub mod tolerance;
pub mod whisker;
