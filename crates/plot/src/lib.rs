//! Figures for causarm, drawn from plain data: line panels with a shaded spread (the mental
//! simulation's error E(k), Fig. 5.1; experiment 3's curves), heat maps with a colour bar (mean
//! |SHAP value| of every input on every output, Figs. 5.2 and 5.4), grids of value-vs-contribution
//! scatter panels (Fig. 5.5) and bipartite relation graphs.
//!
//! The crate knows nothing of models, explainers or the simulator: a figure is described by
//! names, points and matrices ([`LinePanel`] of [`Series`], [`HeatMapData`], [`DependencePanel`],
//! [`RelationGraph`]), and the caller turns its own types into them. Each `write_*` function
//! takes the data, a style (titles, axis labels, sizes; `Default` gives the thesis's) and a path.
//!
//! - The format follows the extension: `.svg` or `.png`. Every figure is drawn once, with
//!   plotters, as SVG; a PNG is that SVG rasterised by resvg. Both use the embedded DejaVu Sans,
//!   so they look the same and need no system fonts, and the same data give the same bytes on
//!   every machine and whatever the process drew before.
//! - Files are written atomically (a temporary file in the same folder, then a rename), so a
//!   reader never sees half a figure.
//! - Tick labels are plain decimals with the digits their step needs (scientific notation only
//!   for tiny or huge axes), and label areas are measured so that axis titles never overlap them.
//! - Data that cannot be drawn (no panels, a NaN, an edge to a node that does not exist) is
//!   refused with a [`PlotError`] naming it, and nothing is written.
//!
//! ```
//! use causarm_plot::{HeatMapData, HeatMapStyle, LinePanel, Series, write_heat_map, write_line_panels};
//!
//! let tmp = tempfile::tempdir()?;
//! let dir = tmp.path();
//! // One panel: a mean error over k steps with one standard deviation around it.
//! let panel = LinePanel {
//!     title: "joints".into(),
//!     x_label: "k".into(),
//!     y_label: "MAE [rad]".into(),
//!     series: vec![Series { name: "FM".into(), points: (1..=10).map(|k| (k as f64, 0.01 * k as f64, 0.002)).collect() }],
//! };
//! write_line_panels(&[panel], dir.join("mental_simulation.svg"), (560, 400))?;
//!
//! // A 2 x 2 heat map: rows are inputs, columns outputs.
//! let (inputs, outputs) = (["a_0".to_string(), "a_mgt".into()], ["theta_0".to_string(), "obj_z".into()]);
//! let map = HeatMapData::new(&[0.5, 0.1, 0.0, 0.9], &inputs, &outputs)?;
//! write_heat_map(&map, dir.join("heat_map.png"), &HeatMapStyle::default())?;
//! assert!(std::fs::read(dir.join("heat_map.png"))?.starts_with(b"\x89PNG"));
//!
//! // A figure's format is its extension's; anything else is refused.
//! assert!(write_heat_map(&map, dir.join("heat_map.jpg"), &HeatMapStyle::default()).is_err());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod axes;
mod dependence;
mod error;
mod figure;
mod graph;
mod heat_map;
mod line;

pub use dependence::{DependencePanel, DependenceStyle, write_dependence_grid};
pub use error::{PlotError, Result};
pub use figure::viridis;
pub use graph::{GraphStyle, RelationEdge, RelationGraph, write_relation_graph};
pub use heat_map::{HeatMapData, HeatMapStyle, write_heat_map};
pub use line::{LinePanel, Series, write_line_panels};
