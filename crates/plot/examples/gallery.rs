//! Writes one figure of each kind from made-up data, as PNG and SVG:
//!
//! `cargo run -p causarm-plot --example gallery -- [OUT_DIR]`
//!
//! `lines.*` (two panels of curves with a shaded spread), `heat_map.*` (a labelled matrix with its
//! colour bar), `dependence.*` (value-vs-contribution panels) and `relations.*` (a bipartite
//! graph of which input acts on which output).

use causarm_plot::{
    DependencePanel, DependenceStyle, GraphStyle, HeatMapData, HeatMapStyle, LinePanel, RelationEdge, RelationGraph,
    Series, write_dependence_grid, write_heat_map, write_line_panels, write_relation_graph,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "target/plot-figures".into()));
    let inputs: Vec<String> = ["theta_0", "theta_1", "obj_x", "mgt", "a_0", "a_1", "a_mgt"].map(String::from).into();
    let outputs: Vec<String> = ["theta_0_next", "theta_1_next", "obj_x_next", "mgt_next"].map(String::from).into();
    // Each output depends mostly on "its" state input and on one action.
    let values: Vec<f64> = (0..inputs.len())
        .flat_map(|i| {
            (0..outputs.len()).map(move |o| if i == o || i == 4 + o % 3 { 0.5 / (1 + o) as f64 } else { 0.01 })
        })
        .collect();
    let curve = |name: &str, rate: f64| Series {
        name: name.into(),
        points: (1..=20).map(|k| (f64::from(k), rate * f64::from(k).sqrt(), 0.2 * rate)).collect(),
    };
    for ext in ["png", "svg"] {
        let panel = |title: &str, scale: f64| LinePanel {
            title: title.into(),
            x_label: "steps k".into(),
            y_label: "mean absolute error".into(),
            series: vec![curve("forward model", 0.01 * scale), curve("no change", 0.03 * scale)],
        };
        write_line_panels(&[panel("joints", 1.0), panel("object", 0.5)], out.join(format!("lines.{ext}")), (560, 400))?;
        let map = HeatMapData::new(&values, &inputs, &outputs)?;
        write_heat_map(
            &map,
            out.join(format!("heat_map.{ext}")),
            &HeatMapStyle { title: "mean |contribution| of every input".into(), ..Default::default() },
        )?;
        let panels: Vec<DependencePanel> = [("a_0", "theta_0_next", 0.8), ("a_mgt", "mgt_next", -0.4)]
            .iter()
            .map(|&(input, output, slope)| DependencePanel {
                input: input.into(),
                output: output.into(),
                points: (0..60)
                    .map(|k| f64::from(k) / 30.0 - 1.0)
                    .map(|x| (x, slope * x + 0.02 * (7.0 * x).sin()))
                    .collect(),
                pearson: slope.signum() * 0.99,
                spearman: slope.signum(),
            })
            .collect();
        write_dependence_grid(
            &panels,
            out.join(format!("dependence.{ext}")),
            &DependenceStyle { title: "value against contribution".into(), columns: 2, ..Default::default() },
        )?;
        let edge = |from, to, strength| RelationEdge { from, to, strength, kind: usize::from(strength < 0.5) };
        let graph = RelationGraph {
            left: inputs[4..].to_vec(),
            right: outputs.clone(),
            edges: vec![edge(0, 0, 1.0), edge(1, 1, 0.6), edge(2, 3, 0.9), edge(0, 2, 0.3)],
            kinds: vec![("strong".into(), (31, 119, 180)), ("weak".into(), (230, 120, 0))],
        };
        write_relation_graph(&graph, out.join(format!("relations.{ext}")), &GraphStyle::default())?;
    }
    println!("figures in {}", out.display());
    Ok(())
}
