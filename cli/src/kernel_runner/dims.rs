//! The sizes the kernels' shape patterns are made of, one table for every adapter: a named size
//! is bound by the first tensor that has it and must agree in the others (`kernel list` prints
//! the names), a fixed one is checked as it is.

use super::tensors::Dim;

pub const N: Dim = Dim::Named("N");
pub const C: Dim = Dim::Named("C");
pub const H: Dim = Dim::Named("H");
pub const W: Dim = Dim::Named("W");
pub const F: Dim = Dim::Named("F");
pub const V: Dim = Dim::Named("V");
pub const S: Dim = Dim::Named("S");
pub const E: Dim = Dim::Named("E");
pub const IN: Dim = Dim::Named("In");
pub const OUT: Dim = Dim::Named("Out");
pub const CIN: Dim = Dim::Named("Cin");
pub const COUT: Dim = Dim::Named("Cout");
pub const H2: Dim = Dim::Named("ceil(H/2)");
pub const W2: Dim = Dim::Named("ceil(W/2)");
pub const HX2: Dim = Dim::Named("2H");
pub const WX2: Dim = Dim::Named("2W");
pub const OH: Dim = Dim::Named("OH");
pub const OW: Dim = Dim::Named("OW");
pub const D1: Dim = Dim::Fixed(1);
pub const D2: Dim = Dim::Fixed(2);
pub const D3: Dim = Dim::Fixed(3);
pub const D4: Dim = Dim::Fixed(4);
pub const D6: Dim = Dim::Fixed(6);
