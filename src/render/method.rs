//! The reflection renderer's shading methods (see [`crate::render`] for what each computes),
//! selectable by name. The names are the command-line and Python spelling.

use crate::error::{invalid, Error};
use std::fmt;
use std::str::FromStr;

/// How the mirror's colour is found from the reflected direction R.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    /// R looked up in the lat-long environment: the approximation-free answer.
    Exact,
    /// Per-pixel R, in this camera's eye space, looked up in a sphere map made for this view.
    SpheremapPixel,
    /// GL fixed-function texgen at the hit triangle's vertices, (u, v) interpolated.
    SpheremapVertex,
    /// A map made for another view, looked up with R rotated into that view's eye space.
    SpheremapStale,
    /// A map made for another view, looked up with R in the current eye space (a matcap).
    SpheremapEyelocked,
}

impl Method {
    /// Every method, in the order they are documented.
    pub const ALL: [Method; 5] = [
        Method::Exact,
        Method::SpheremapPixel,
        Method::SpheremapVertex,
        Method::SpheremapStale,
        Method::SpheremapEyelocked,
    ];

    /// The method's name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Exact => "exact",
            Method::SpheremapPixel => "spheremap-pixel",
            Method::SpheremapVertex => "spheremap-vertex",
            Method::SpheremapStale => "spheremap-stale",
            Method::SpheremapEyelocked => "spheremap-eyelocked",
        }
    }

    /// True for every method that reads a sphere map.
    pub fn uses_map(self) -> bool {
        self != Method::Exact
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self, Error> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                invalid!(
                    "unknown shading method {s:?}; choose from {}",
                    names.join(", ")
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_list_the_valid_ones() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
        }
        let e = "spheremap".parse::<Method>().unwrap_err().to_string();
        assert!(
            e.contains("\"spheremap\"") && e.contains("spheremap-eyelocked"),
            "{e}"
        );
    }
}
