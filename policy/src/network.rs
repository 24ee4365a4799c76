//! Flat parameter storage shared by every network: [`ParamLayout`], the [`Network`] trait and
//! [`Gradients`].
//!
//! A network keeps all its parameters in one `Vec<f32>`; its [`ParamLayout`] names the tensors in
//! that vector, in order, with PyTorch names and shapes (`0.weight` is `[out, in]` row-major,
//! `0.bias` is `[out]`). Gradients, Adam moments and target networks use the same layout, so
//! optimiser steps, soft updates, gradient norms and checkpoints are loops over one slice.

use std::ops::Range;

/// One named tensor in a [`ParamLayout`].
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct TensorSpec {
    /// PyTorch-style name relative to the network, e.g. `0.weight` or `trunk.2.bias`.
    pub name: String,
    /// Shape, outermost first (`[out, in]` for a weight).
    pub shape: Vec<usize>,
}

impl TensorSpec {
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
}

/// The tensors of a network's flat parameter vector, in storage order.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash)]
pub struct ParamLayout {
    tensors: Vec<TensorSpec>,
    offsets: Vec<usize>,
    len: usize,
}

impl ParamLayout {
    /// An empty layout.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends a tensor and returns its offset in the flat vector.
    pub fn push(&mut self, name: impl Into<String>, shape: &[usize]) -> usize {
        let spec = TensorSpec {
            name: name.into(),
            shape: shape.to_vec(),
        };
        let offset = self.len;
        self.len += spec.numel();
        self.offsets.push(offset);
        self.tensors.push(spec);
        offset
    }

    /// The tensors, in storage order.
    pub fn tensors(&self) -> &[TensorSpec] {
        &self.tensors
    }

    /// Total number of parameters.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the layout holds no parameters.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Each tensor with its range in the flat vector.
    pub fn iter(&self) -> impl Iterator<Item = (&TensorSpec, Range<usize>)> + '_ {
        self.tensors
            .iter()
            .zip(&self.offsets)
            .map(|(t, &o)| (t, o..o + t.numel()))
    }

    /// The range of the tensor called `name`.
    pub fn range(&self, name: &str) -> Option<Range<usize>> {
        self.iter().find(|(t, _)| t.name == name).map(|(_, r)| r)
    }
}

/// A network: a flat parameter vector and the layout that names its tensors.
///
/// Object safe, so checkpoints can take `&dyn Network`.
pub trait Network {
    /// The tensors of [`Network::params`].
    fn layout(&self) -> &ParamLayout;
    /// All parameters, laid out as [`Network::layout`] says.
    fn params(&self) -> &[f32];
    /// All parameters, mutably (optimisers, soft updates, checkpoint loading).
    fn params_mut(&mut self) -> &mut [f32];
    /// A zeroed gradient with this network's layout.
    fn zero_gradients(&self) -> Gradients {
        Gradients::new(self.layout().clone())
    }
    /// The parameters of one tensor by name.
    fn tensor(&self, name: &str) -> Option<&[f32]> {
        self.layout().range(name).map(|r| &self.params()[r])
    }
}

/// Accumulated `dL/dtheta` for one network, with that network's layout.
///
/// Backward passes *add* into it; call [`Gradients::zero`] before each minibatch.
#[derive(Debug, Clone, PartialEq)]
pub struct Gradients {
    layout: ParamLayout,
    data: Vec<f32>,
}

impl Gradients {
    /// Zeros with the given layout.
    pub fn new(layout: ParamLayout) -> Self {
        let data = vec![0.0; layout.len()];
        Self { layout, data }
    }

    /// The layout (the same as the network's).
    pub fn layout(&self) -> &ParamLayout {
        &self.layout
    }

    /// Sets every entry to zero.
    pub fn zero(&mut self) {
        self.data.fill(0.0);
    }

    /// The flat gradient.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// The flat gradient, mutably.
    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// The gradient of one tensor by name.
    pub fn tensor(&self, name: &str) -> Option<&[f32]> {
        self.layout.range(name).map(|r| &self.data[r])
    }

    /// Euclidean norm over all entries (accumulated in `f64`).
    pub fn norm(&self) -> f32 {
        l2_norm(&self.data)
    }

    /// Multiplies every entry by `factor` (e.g. `1 / batch` for a mean loss).
    pub fn scale(&mut self, factor: f32) {
        self.data.iter_mut().for_each(|g| *g *= factor);
    }

    /// Adds another gradient of the same layout (e.g. gradients uploaded by several UAVs).
    ///
    /// # Panics
    /// If the layouts differ.
    pub fn add(&mut self, other: &Gradients) {
        assert_eq!(
            self.layout, other.layout,
            "adding gradients of different networks"
        );
        self.data
            .iter_mut()
            .zip(&other.data)
            .for_each(|(a, b)| *a += b);
    }
}

/// Euclidean norm of a slice, accumulated in `f64`.
pub(crate) fn l2_norm(v: &[f32]) -> f32 {
    crate::simd::l2_norm(v)
}

/// Checks that a gradient buffer belongs to a network with `layout` (by length; cheap).
pub(crate) fn check_grads(layout: &ParamLayout, grads: &Gradients) {
    assert_eq!(
        layout.len(),
        grads.data.len(),
        "gradient buffer does not belong to this network"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_offsets_follow_push_order() {
        let mut l = ParamLayout::new();
        assert_eq!(l.push("0.weight", &[3, 2]), 0);
        assert_eq!(l.push("0.bias", &[3]), 6);
        assert_eq!(l.len(), 9);
        assert_eq!(l.range("0.bias"), Some(6..9));
        assert_eq!(l.range("1.bias"), None);
        let mut g = Gradients::new(l.clone());
        g.as_mut_slice()[6] = 3.0;
        g.as_mut_slice()[7] = 4.0;
        assert_eq!(g.norm(), 5.0);
        assert_eq!(g.tensor("0.bias"), Some(&[3.0, 4.0, 0.0][..]));
        let h = g.clone();
        g.add(&h);
        g.scale(0.5);
        assert_eq!(g, h);
        g.zero();
        assert_eq!(g.norm(), 0.0);
    }
}
