//! Metrics: definitions, bootstrap confidence intervals, tables and regression comparison.
