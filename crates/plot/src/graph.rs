//! Relation graphs: a bipartite figure of which inputs act on which outputs.

use crate::error::{PlotError, Result};
use crate::figure::{AXIS_FONT, Figure, PAD, TITLE_FONT, font, plot_err, text_width, write_figure};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// One edge of a [`RelationGraph`]: input `from` (left) acts on output `to` (right).
#[derive(Debug, Clone, PartialEq)]
pub struct RelationEdge {
    /// Index into [`RelationGraph::left`].
    pub from: usize,
    /// Index into [`RelationGraph::right`].
    pub to: usize,
    /// Strength in `[0, 1]` (e.g. a share of a map's largest cell; clamped): the line's width.
    pub strength: f64,
    /// Index into [`RelationGraph::kinds`]: the line's colour and legend entry.
    pub kind: usize,
}

/// A bipartite graph of relations: inputs on the left, outputs on the right, one line per edge.
#[derive(Debug, Clone, PartialEq)]
pub struct RelationGraph {
    /// Input names, top to bottom.
    pub left: Vec<String>,
    /// Output names, top to bottom.
    pub right: Vec<String>,
    /// The edges (drawn weakest first, so strong ones lie on top).
    pub edges: Vec<RelationEdge>,
    /// Edge kinds: legend text and colour as RGB (e.g. "both", "SHAP only").
    pub kinds: Vec<(String, (u8, u8, u8))>,
}

/// Labels and size of a relation graph.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphStyle {
    /// Title above the graph (empty for none).
    pub title: String,
    /// Heading of the left column.
    pub left_label: String,
    /// Heading of the right column.
    pub right_label: String,
    /// Line width of a strength-1 edge, in pixels (a strength-0 edge is 1 pixel wide).
    pub max_width: f64,
    /// Vertical distance between two nodes of the longer column, in pixels.
    pub row_height: u32,
}

impl Default for GraphStyle {
    fn default() -> Self {
        Self {
            title: String::new(),
            left_label: "input".into(),
            right_label: "output".into(),
            max_width: 9.0,
            row_height: 26,
        }
    }
}

struct GraphFigure<'a> {
    graph: &'a RelationGraph,
    style: &'a GraphStyle,
    width: i32,
    height: i32,
    left_x: i32,
    right_x: i32,
    top: i32,
    span: i32,
}

const NODE_FONT: f64 = 16.0;

impl<'a> GraphFigure<'a> {
    fn new(graph: &'a RelationGraph, style: &'a GraphStyle) -> Self {
        let widest = |names: &[String]| names.iter().map(|n| text_width(n, NODE_FONT)).max().unwrap_or(0) as i32;
        let title_h = if style.title.is_empty() { 0 } else { TITLE_FONT as i32 + 16 };
        let top = PAD + title_h + AXIS_FONT as i32 + 14;
        let rows = graph.left.len().max(graph.right.len()).max(2) as i32;
        let span = (rows - 1) * style.row_height.clamp(10, 200) as i32;
        let left_x = PAD + widest(&graph.left) + 12;
        let right_x = left_x + 360;
        let legend_h = graph.kinds.len() as i32 * (NODE_FONT as i32 + 8);
        // With room to spare: the title is centred on the figure.
        let title_w = (text_width(&style.title, TITLE_FONT) as f64 * 1.3) as i32;
        let width = (right_x + 12 + widest(&graph.right) + PAD).max(PAD * 2 + title_w);
        let height = top + span + 24 + legend_h + PAD;
        Self { graph, style, width, height, left_x, right_x, top, span }
    }

    fn y(&self, i: usize, n: usize) -> i32 {
        if n <= 1 { self.top + self.span / 2 } else { self.top + (i as i32 * self.span) / (n as i32 - 1) }
    }
}

impl Figure for GraphFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (self.width as u32, self.height as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String> {
        let (g, style) = (self.graph, self.style);
        root.fill(&WHITE).map_err(plot_err)?;
        if !style.title.is_empty() {
            let t = font(TITLE_FONT).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top));
            root.draw_text(&style.title, &t, (self.width / 2, PAD)).map_err(plot_err)?;
        }
        let heading = font(AXIS_FONT).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Bottom));
        let head_y = self.top - 14;
        root.draw_text(&style.left_label, &heading, (self.left_x, head_y)).map_err(plot_err)?;
        root.draw_text(&style.right_label, &heading, (self.right_x, head_y)).map_err(plot_err)?;
        let mut edges: Vec<&RelationEdge> = g.edges.iter().collect();
        edges.sort_by(|a, b| a.strength.total_cmp(&b.strength));
        for e in edges {
            let colour = g.kinds.get(e.kind).map_or(BLACK, |k| RGBColor(k.1.0, k.1.1, k.1.2));
            let w = 1.0 + style.max_width.max(0.0) * e.strength.clamp(0.0, 1.0);
            let (a, b) = ((self.left_x, self.y(e.from, g.left.len())), (self.right_x, self.y(e.to, g.right.len())));
            root.draw(&PathElement::new(vec![a, b], colour.mix(0.75).stroke_width(w.round() as u32)))
                .map_err(plot_err)?;
        }
        let node = |x: i32, y: i32| Circle::new((x, y), 4, BLACK.filled());
        let lstyle = font(NODE_FONT).color(&BLACK).pos(Pos::new(HPos::Right, VPos::Center));
        for (i, n) in g.left.iter().enumerate() {
            let y = self.y(i, g.left.len());
            root.draw(&node(self.left_x, y)).map_err(plot_err)?;
            root.draw_text(n, &lstyle, (self.left_x - 10, y)).map_err(plot_err)?;
        }
        let rstyle = font(NODE_FONT).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center));
        for (i, n) in g.right.iter().enumerate() {
            let y = self.y(i, g.right.len());
            root.draw(&node(self.right_x, y)).map_err(plot_err)?;
            root.draw_text(n, &rstyle, (self.right_x + 10, y)).map_err(plot_err)?;
        }
        let key = font(NODE_FONT).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center));
        for (k, (label, (r, gr, b))) in g.kinds.iter().enumerate() {
            let colour = RGBColor(*r, *gr, *b);
            let y = self.top + self.span + 24 + k as i32 * (NODE_FONT as i32 + 8);
            root.draw(&PathElement::new(vec![(PAD, y), (PAD + 40, y)], colour.stroke_width(4))).map_err(plot_err)?;
            root.draw_text(label, &key, (PAD + 50, y)).map_err(plot_err)?;
        }
        Ok(())
    }
}

/// Writes `graph` as a bipartite figure (PNG or SVG by the extension of `path`): inputs on the
/// left, outputs on the right, each edge a line whose width grows with its strength and whose
/// colour is its kind's, with a legend of the kinds. An edge naming a node or kind that does not
/// exist, or a strength that is not finite, is refused.
pub fn write_relation_graph(graph: &RelationGraph, path: impl AsRef<Path>, style: &GraphStyle) -> Result<()> {
    if graph.left.is_empty() || graph.right.is_empty() {
        return Err(PlotError::Empty("the relation graph"));
    }
    for e in &graph.edges {
        if e.from >= graph.left.len() || e.to >= graph.right.len() || e.kind >= graph.kinds.len() {
            return Err(PlotError::InvalidArgument(format!(
                "edge {} -> {} (kind {}) is out of range: {} inputs, {} outputs, {} kinds",
                e.from,
                e.to,
                e.kind,
                graph.left.len(),
                graph.right.len(),
                graph.kinds.len()
            )));
        }
        if !e.strength.is_finite() {
            return Err(PlotError::InvalidArgument(format!("edge {} -> {} has strength {}", e.from, e.to, e.strength)));
        }
    }
    write_figure(&GraphFigure::new(graph, style), path.as_ref())
}
