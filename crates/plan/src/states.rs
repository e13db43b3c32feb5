//! Checks of state buffers against a layout, shared by the planners, the action models and the
//! executor.

use crate::error::{PlanError, Result};
use causarm_layout::Layout;

/// The layout as `name(size), ...`, for error messages.
pub(crate) fn summarise(layout: &Layout) -> String {
    let groups: Vec<String> = layout.state.iter().map(|g| format!("{}({})", g.name, g.len())).collect();
    format!("[{}]", groups.join(", "))
}

/// One state of the layout's width with every value finite.
pub(crate) fn check_state(layout: &Layout, what: &str, state: &[f64]) -> Result<()> {
    if state.len() != layout.state_dim() {
        return Err(PlanError::Width {
            what: what.into(),
            expected: layout.state_dim(),
            got: state.len(),
            layout: summarise(layout),
        });
    }
    check_finite(layout, what, state)
}

/// A whole number of states of the layout's width (at least one) with every value finite.
pub(crate) fn check_rows(layout: &Layout, what: &str, values: &[f64]) -> Result<usize> {
    let width = layout.state_dim();
    if values.is_empty() {
        return Err(PlanError::Length { what: what.into(), got: 0, reason: "at least one state is needed".into() });
    }
    if !values.len().is_multiple_of(width) {
        return Err(PlanError::Ragged { what: what.into(), values: values.len(), width });
    }
    check_finite(layout, what, values)?;
    Ok(values.len() / width)
}

/// Every value finite; the error names the row and the column.
pub(crate) fn check_finite(layout: &Layout, what: &str, values: &[f64]) -> Result<()> {
    let width = layout.state_dim().max(1);
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PlanError::NonFinite {
            what: what.into(),
            row: i / width,
            column: layout
                .state_columns()
                .get(i % width)
                .map_or_else(|| format!("#{}", i % width), |c| (*c).to_owned()),
            value: values[i],
        }),
    }
}
