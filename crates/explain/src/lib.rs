//! causarm-explain: not yet built.
//!
//! This crate will hold DeepSHAP, KernelSHAP and exact Shapley values over a model seen as a chain
//! of dense layers or a batch-predict function, and the heat maps and dependence plots of the
//! thesis. It depends on no Burn and no other causarm crate.
#![deny(missing_docs)]
