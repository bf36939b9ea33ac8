//! Marginal covariances of a solved graph (GTSAM's `Marginals`): the Cholesky factor of the
//! information matrix at the solution, and per-variable block columns of its inverse.

use nalgebra::DMatrix;

use super::batch::{assemble, SolveError};
use super::factor::{Key, Values};
use super::graph::{factor_indices, pattern, FactorGraph};
use super::isam::block_of_inverse;
use super::linear::{Cholesky, NormalEquations, Ordering};

/// The factorized information matrix of a graph at a linearization point.
#[derive(Debug)]
pub struct Marginals {
    values: Values,
    ne: NormalEquations,
    chol: Cholesky,
}

impl Marginals {
    /// Linearizes `graph` at `values` and factors the information matrix.
    pub fn new(graph: &FactorGraph, values: &Values) -> Result<Self, SolveError> {
        graph.check(values)?;
        let (idx, _) = factor_indices(&graph.factors, values)?;
        let mut ne = pattern(&graph.factors, values)?;
        let mut lins = Vec::new();
        assemble(graph, values, &idx, &mut ne, &mut lins)?;
        let mut chol = Cholesky::analyze(&ne, &Ordering::Amd)?;
        chol.factorize(&ne)?;
        Ok(Self {
            values: values.clone(),
            ne,
            chol,
        })
    }

    /// The marginal covariance of one variable in its tangent order.
    pub fn covariance(&mut self, key: &Key) -> Result<DMatrix<f64>, SolveError> {
        let v = self
            .values
            .position(key)
            .ok_or(SolveError::UnknownKey(*key))?;
        Ok(block_of_inverse(&self.ne, &mut self.chol, v, key.dim()))
    }
}
