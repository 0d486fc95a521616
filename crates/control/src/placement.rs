//! Where the Gaussians of a network sit and how wide they are.
//!
//! A [`Basis`] evaluates `nodes` Gaussians h_i(v) = exp(-sum_c (v_c w_c - c_ic)^2 / b^2) over an
//! input v. `w_c` scales coordinate c: 1 for the textbook's fixed placement (one width b for
//! every coordinate, evaluated exactly as before, so the paper cell stays bit-identical), and
//! 1 / width_c with b = 1 for the automatic one, where every coordinate has its own width.
//!
//! **Fixed** ([`Layout::fixed`]): the textbook's centres, `nodes` values spread evenly over
//! `position_centres` (and `velocity_centres` for the velocity half of z), node i taking the
//! i-th value in every coordinate: the centres lie on the diagonal of the input box.
//!
//! **Auto** ([`Layout::auto`]): the box of each input coordinate is the range the reference
//! covers over the run ([`Coverage`]), widened by `margin` of itself on each side. A diagonal
//! of centres would be a poor cover of it: the basis values would depend only on the distance
//! to the diagonal and the position along it, so points mirrored across the diagonal (the two
//! halves of the paper's circle) would look the same to the network. Instead the centres form
//! a rank-1 lattice: node i has level (i g_c mod nodes) in coordinate c, with g = (1, a, a^2, ...)
//! and `a` the generator that keeps the nodes furthest apart. Every coordinate still takes
//! each of the `nodes` evenly spaced values once (a Latin hypercube), but in a different order
//! per coordinate, so the centres spread over the whole box. Each coordinate's width is
//! `width_per_spacing` times the lattice's mean nearest-neighbour spacing measured in that
//! coordinate's span: neighbouring Gaussians overlap at exp(-1) of their peak. A coordinate
//! the reference never moves along gets no width at all (w_c = 0): the network is constant
//! along it.

use nalgebra::{DMatrix, DVector};
use nerve_config::{DEFAULT_PLACEMENT_MARGIN, DEFAULT_WIDTH_PER_SPACING, RbfConfig};

/// The range a reference covers over a run, per coordinate of its space.
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    /// [lowest, highest] position per coordinate.
    pub position: Vec<[f64; 2]>,
    /// [lowest, highest] velocity per coordinate.
    pub velocity: Vec<[f64; 2]>,
}

/// `nodes` Gaussians over an input of fixed dimension.
#[derive(Debug, Clone)]
pub struct Basis {
    /// One row per node, in scaled coordinates.
    centres: DMatrix<f64>,
    /// Per-coordinate scale w_c applied to the input before comparing with the centres.
    scale: Vec<f64>,
    inv_width_sq: f64,
}

impl Basis {
    pub fn nodes(&self) -> usize {
        self.centres.nrows()
    }

    /// Node i's centre in the input's own units (coordinates the basis ignores read 0).
    pub fn centre(&self, i: usize) -> Vec<f64> {
        self.scale
            .iter()
            .enumerate()
            .map(|(c, &w)| {
                if w > 0.0 {
                    self.centres[(i, c)] / w
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// The basis values at `v`. Allocation-free.
    pub fn evaluate(&self, v: &[f64], out: &mut DVector<f64>) {
        for i in 0..self.centres.nrows() {
            let mut d2 = 0.0;
            for (c, &vc) in v.iter().enumerate() {
                let d = vc * self.scale[c] - self.centres[(i, c)];
                d2 += d * d;
            }
            out[i] = (-d2 * self.inv_width_sq).exp();
        }
    }
}

/// The two bases of the networks: xi = eta over s, zeta over z = [s; ds].
#[derive(Debug, Clone)]
pub struct Layout {
    pub s: Basis,
    pub z: Basis,
}

/// Node i's value on an evenly spread [from, to].
fn spread(range: [f64; 2], i: usize, nodes: usize) -> f64 {
    if nodes == 1 {
        0.5 * (range[0] + range[1])
    } else {
        range[0] + (range[1] - range[0]) * i as f64 / (nodes - 1) as f64
    }
}

impl Layout {
    /// The textbook's placement (`placement = "fixed"`) for inputs s of `s_dim` coordinates.
    pub fn fixed(cfg: &RbfConfig, s_dim: usize) -> Self {
        let nodes = cfg.nodes;
        let position = cfg.position_centres.expect("validated: fixed placement");
        let velocity = cfg.velocity_centres.expect("validated: fixed placement");
        let width = cfg.width.expect("validated: fixed placement");
        let basis = |centres: DMatrix<f64>| Basis {
            scale: vec![1.0; centres.ncols()],
            centres,
            inv_width_sq: 1.0 / (width * width),
        };
        Self {
            s: basis(DMatrix::from_fn(nodes, s_dim, |i, _| {
                spread(position, i, nodes)
            })),
            z: basis(DMatrix::from_fn(nodes, 2 * s_dim, |i, c| {
                spread(if c < s_dim { position } else { velocity }, i, nodes)
            })),
        }
    }

    /// Centres and widths from the reference's coverage (`placement = "auto"`); the network
    /// inputs are the coverage's coordinates (s = position, z = [position; velocity]).
    pub fn auto(cfg: &RbfConfig, coverage: &Coverage) -> Self {
        let margin = cfg.margin.unwrap_or(DEFAULT_PLACEMENT_MARGIN);
        let per_spacing = cfg.width_per_spacing.unwrap_or(DEFAULT_WIDTH_PER_SPACING);
        let z_ranges: Vec<[f64; 2]> = coverage
            .position
            .iter()
            .chain(&coverage.velocity)
            .copied()
            .collect();
        Self {
            s: lattice_basis(cfg.nodes, &coverage.position, margin, per_spacing),
            z: lattice_basis(cfg.nodes, &z_ranges, margin, per_spacing),
        }
    }
}

/// A lattice of `nodes` centres over the boxes `ranges` (each widened by `margin`).
fn lattice_basis(nodes: usize, ranges: &[[f64; 2]], margin: f64, per_spacing: f64) -> Basis {
    let dims = ranges.len();
    let levels = lattice(nodes, dims);
    let unit = |l: usize| {
        if nodes == 1 {
            0.5
        } else {
            l as f64 / (nodes - 1) as f64
        }
    };
    let spacing = mean_nearest_spacing(&levels, nodes, dims, unit);
    let mut scale = vec![0.0; dims];
    let mut centres = DMatrix::zeros(nodes, dims);
    for (c, &[lo, hi]) in ranges.iter().enumerate() {
        let span = hi - lo;
        // A coordinate the reference does not move along: the basis ignores it.
        if span <= 1e-12 * lo.abs().max(hi.abs()).max(1.0) {
            continue;
        }
        let (from, width) = (lo - margin * span, (1.0 + 2.0 * margin) * span);
        scale[c] = 1.0 / (per_spacing * spacing * width);
        for i in 0..nodes {
            centres[(i, c)] = (from + unit(levels[i * dims + c]) * width) * scale[c];
        }
    }
    Basis {
        centres,
        scale,
        inv_width_sq: 1.0,
    }
}

/// The level (0..nodes) of node i in coordinate c, at `[i * dims + c]`: i g_c mod nodes with
/// g = (1, a, a^2, ...) mod nodes and the generator a that maximises the smallest distance
/// between nodes on the unit torus (the figure of merit of lattice rules; the distance in the
/// box is never smaller).
fn lattice(nodes: usize, dims: usize) -> Vec<usize> {
    let generator = |a: usize| {
        let mut g = vec![1 % nodes.max(1); dims];
        for c in 1..dims {
            g[c] = g[c - 1] * a % nodes;
        }
        g
    };
    let torus_gap = |g: &[usize]| {
        // A rank-1 lattice is a group: the smallest distance is the one from node 0.
        (1..nodes)
            .map(|i| {
                g.iter()
                    .map(|&gc| {
                        let x = (i * gc % nodes) as f64 / nodes as f64;
                        let d = x.min(1.0 - x);
                        d * d
                    })
                    .sum::<f64>()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let best = (1..nodes.max(2))
        .filter(|&a| gcd(a, nodes) == 1)
        .map(|a| (a, torus_gap(&generator(a))))
        // First best wins: a = 1 (the diagonal) only when nothing is better.
        .fold((1, f64::NEG_INFINITY), |best, (a, gap)| {
            if gap > best.1 { (a, gap) } else { best }
        })
        .0;
    let g = generator(best);
    (0..nodes)
        .flat_map(|i| g.iter().map(move |&gc| i * gc % nodes.max(1)))
        .collect()
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// Mean distance from each node to its nearest neighbour, in unit-box coordinates; for one
/// node (nothing to space from) the whole box.
fn mean_nearest_spacing(
    levels: &[usize],
    nodes: usize,
    dims: usize,
    unit: impl Fn(usize) -> f64,
) -> f64 {
    if nodes < 2 || dims == 0 {
        return 1.0;
    }
    let distance_sq = |i: usize, j: usize| {
        (0..dims)
            .map(|c| unit(levels[i * dims + c]) - unit(levels[j * dims + c]))
            .map(|d| d * d)
            .sum::<f64>()
    };
    let total: f64 = (0..nodes)
        .map(|i| {
            (0..nodes)
                .filter(|&j| j != i)
                .map(|j| distance_sq(i, j))
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .sum();
    total / nodes as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lattice_is_a_latin_hypercube_off_the_diagonal() {
        let (nodes, dims) = (7, 4);
        let levels = lattice(nodes, dims);
        for c in 0..dims {
            let mut column: Vec<usize> = (0..nodes).map(|i| levels[i * dims + c]).collect();
            column.sort();
            assert_eq!(column, (0..nodes).collect::<Vec<_>>(), "coordinate {c}");
        }
        let diagonal = (0..nodes).all(|i| levels[i * dims + 1] == levels[i * dims]);
        assert!(!diagonal, "{levels:?}");
    }

    #[test]
    fn mean_spacing_of_evenly_spread_points_is_their_step() {
        let levels: Vec<usize> = (0..5).collect();
        let h = mean_nearest_spacing(&levels, 5, 1, |l| l as f64 / 4.0);
        assert!((h - 0.25).abs() < 1e-15);
    }
}
