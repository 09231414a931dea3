//! Junction corners, and how their reprojection residuals count: one model for the pose
//! ([`crate::pnp`]) and the target's refinement ([`crate::refine_target`]).
//!
//! A junction corner stands on another face of the target, as the low edge of a tilted marker's wedge
//! stands on the face below it. There the print ends where two surfaces meet, and in an image the edge
//! between the two corners is where they meet: a face in front cuts it, a gap or the other face's shading
//! moves it, so the corners a detector finds there slide along the marker's side edges (the same way in
//! every view). Across the side edge the image still fixes such a corner; along it, only the printed square
//! does. So where a target's corners are the prints' own, a junction corner's residual counts only across
//! its side edge ([`Counted::Across`]).

use super::{COPLANAR_COS, JUNCTION_DISTANCE_M, Target};
use crate::lsq::normal::Row;
use nalgebra::{Point2, SMatrix, Vector2};

crate::named_enum! {
    /// How junction corners' residuals count.
    pub enum JunctionMode ("junction mode") {
        /// Across where the corners are the prints' own (a target that [names its
        /// junctions](Target::names_junctions), as built or refined, or the corners that `refine-target`
        /// solves for), the whole residual for a design's corners (where the surfaces meet, as the image
        /// shows).
        Auto = "auto",
        /// Only across the side edge from the corner to its marker's corner clear of the junction.
        Across = "across",
        /// All of it, as any corner's.
        Point = "point",
    }
}

impl JunctionMode {
    /// Whether junction corners count only across their side edges, for corners that are the prints' own
    /// (`prints`) or not.
    pub fn across(self, prints: bool) -> bool {
        match self {
            Self::Auto => prints,
            Self::Across => true,
            Self::Point => false,
        }
    }
}

/// The part of one corner's reprojection residual (projected minus observed, pixels) that counts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Counted {
    /// All of it.
    #[default]
    Whole,
    /// Its component along this unit vector of the image: the normal of a junction corner's side edge.
    Across(Vector2<f64>),
}

impl Counted {
    /// Across the side edge from `corner_px` to `partner_px` in the image (the whole residual where the
    /// two coincide).
    pub fn across_side_edge(corner_px: &Point2<f64>, partner_px: &Point2<f64>) -> Self {
        match (partner_px - corner_px).try_normalize(1e-9) {
            Some(d) => Self::Across(Vector2::new(-d.y, d.x)),
            None => Self::Whole,
        }
    }

    /// How many scalar residuals a corner counted so gives: both pixel axes, or the one direction across.
    pub fn residuals(&self) -> usize {
        match self {
            Self::Whole => 2,
            Self::Across(_) => 1,
        }
    }

    /// The part of `residual` that counts.
    pub fn residual(&self, residual: Vector2<f64>) -> Vector2<f64> {
        match self {
            Self::Whole => residual,
            Self::Across(n) => n * n.dot(&residual),
        }
    }

    /// The scalar residual rows of a corner whose residual is `residual` with Jacobian `jacobian` (2 x `C`),
    /// and how many of the two there are: both pixel axes, or the one direction across.
    #[inline(always)]
    pub fn rows<const C: usize>(
        &self,
        residual: &Vector2<f64>,
        jacobian: &SMatrix<f64, 2, C>,
    ) -> ([Row<C>; 2], usize) {
        let row = |r: usize| -> [f64; C] { std::array::from_fn(|k| jacobian[(r, k)]) };
        match self {
            Self::Whole => ([(row(0), residual.x), (row(1), residual.y)], self.residuals()),
            Self::Across(n) => {
                let across = std::array::from_fn(|k| n.x * jacobian[(0, k)] + n.y * jacobian[(1, k)]);
                ([(across, n.x * residual.x + n.y * residual.y), ([0.0; C], 0.0)], self.residuals())
            }
        }
    }
}

impl Target {
    /// Per marker, which corners are junction corners: they stand (within [`JUNCTION_DISTANCE_M`]) on the
    /// plane of another of the target's faces ([`plane_groups`](Self::plane_groups)). The planes are
    /// unbounded: a corner that happens to lie on a distant face's plane counts too. A target that [names
    /// its junctions](Self::names_junctions) (a built or refined one, whose faces no longer meet exactly)
    /// answers with those, a marker without [`TargetMarker::junction`](super::TargetMarker::junction)
    /// having none.
    pub fn junction_corners(&self) -> Vec<[bool; 4]> {
        if self.names_junctions() {
            return self.markers.iter().map(|m| m.junction.unwrap_or_default()).collect();
        }
        let planes: Vec<_> = self
            .plane_groups()
            .iter()
            .map(|g| (self.markers[g[0]].normal(), self.markers[g[0]].corners_m[0]))
            .collect();
        self.markers
            .iter()
            .map(|m| {
                let own = m.normal();
                std::array::from_fn(|k| {
                    planes.iter().any(|(n, o)| {
                        n.dot(&own) <= COPLANAR_COS && (m.corners_m[k] - o).dot(n).abs() < JUNCTION_DISTANCE_M
                    })
                })
            })
            .collect()
    }

    /// For corner `k` of a marker whose junction corners are `on`: its one neighbouring corner clear of the
    /// junction (the other end of the side edge it slides along), `None` unless `k` is a junction corner
    /// with exactly one such neighbour.
    pub fn junction_partner(on: &[bool; 4], k: usize) -> Option<usize> {
        if !on[k] {
            return None;
        }
        let mut clear = [(k + 3) % 4, (k + 1) % 4].into_iter().filter(|&n| !on[n]);
        match (clear.next(), clear.next()) {
            (Some(partner), None) => Some(partner),
            _ => None,
        }
    }

    /// Whether any marker names its junction corners ([`TargetMarker::junction`](super::TargetMarker::junction)).
    pub fn names_junctions(&self) -> bool {
        self.markers.iter().any(|m| m.junction.is_some())
    }

    /// Names every marker's junction corners (`flags` in marker order; `None`: names none, so that they are
    /// found from the corners again).
    pub fn name_junctions(&mut self, flags: Option<&[[bool; 4]]>) {
        for (i, m) in self.markers.iter_mut().enumerate() {
            m.junction = flags.map(|f| f.get(i).copied().unwrap_or_default());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::target::five_face::FiveFaceConfig;
    use nalgebra::Matrix2x3;

    #[test]
    fn the_wedges_low_edges_are_the_junction_corners() {
        let cad = FiveFaceConfig::default().build();
        let junctions = cad.junction_corners();
        for (m, on) in cad.markers.iter().zip(&junctions) {
            // Ids 8 f + 4 .. 8 f + 7 are face f's wedges; their low edge runs from corner 2 to corner 3.
            let wedge = m.id % 8 >= 4;
            assert_eq!(*on, [false, false, wedge, wedge], "marker {}", m.id);
        }
        // Corner 2 slides along the edge to corner 1, corner 3 along the edge to corner 0.
        let wedge = [false, false, true, true];
        assert_eq!(
            (Target::junction_partner(&wedge, 2), Target::junction_partner(&wedge, 3)),
            (Some(1), Some(0))
        );
        assert_eq!(Target::junction_partner(&wedge, 1), None);
        assert_eq!(Target::junction_partner(&[true, true, true, false], 1), None, "no clear neighbour");
    }

    #[test]
    fn across_counts_the_component_across_the_side_edge_only() {
        let counted = Counted::across_side_edge(&Point2::new(10.0, 10.0), &Point2::new(10.0, 30.0));
        assert_eq!(counted, Counted::Across(Vector2::new(-1.0, 0.0)));
        // Along the edge (y) the residual does not count; across it (x) it does.
        assert_eq!(counted.residual(Vector2::new(0.5, 3.0)), Vector2::new(0.5, 0.0));
        let j = Matrix2x3::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0);
        let (rows, n) = counted.rows(&Vector2::new(0.5, 3.0), &j);
        assert_eq!((n, rows[0]), (1, ([-1.0, -2.0, -3.0], -0.5)));
        let (rows, n) = Counted::Whole.rows(&Vector2::new(0.5, 3.0), &j);
        assert_eq!((n, rows), (2, [([1.0, 2.0, 3.0], 0.5), ([4.0, 5.0, 6.0], 3.0)]));
        assert_eq!(Counted::across_side_edge(&Point2::new(1.0, 1.0), &Point2::new(1.0, 1.0)), Counted::Whole);
        assert!(JunctionMode::Auto.across(true) && !JunctionMode::Auto.across(false));
        assert!(JunctionMode::Across.across(false) && !JunctionMode::Point.across(true));
    }
}
