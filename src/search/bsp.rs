//! The BSP tree a genome decodes to, and applying it to a mesh.

use std::borrow::Cow;

use crate::mesh::{Mesh, Plane, Split, SplitError, is_connected, solid_components, split_whole};

/// What applying a tree of cuts to a mesh gave.
#[derive(Clone, Debug, Default)]
pub struct Applied {
    /// Every piece: each connected component of each leaf cell, leaves left to right.
    pub pieces: Vec<Mesh>,
    /// For each cut of the genome, whether it split material in its cell. Inert cuts
    /// still shape the tree but are not counted.
    pub effective: Vec<bool>,
}

impl Applied {
    /// Number of cuts that split material.
    pub fn cut_count(&self) -> usize {
        self.effective.iter().filter(|&&e| e).count()
    }
}

#[derive(Clone, Copy)]
enum Node {
    Leaf,
    Inner {
        plane: usize,
        neg: usize,
        pos: usize,
    },
}

/// The shape of a BSP tree: which node each plane split, without any mesh.
///
/// Each plane after the first descends the tree by the side of its point against each
/// node's plane (negative → left) and splits the leaf cell it lands in; cells are
/// convex, so no mesh test is needed to place it. Node 0 is the root; the children of
/// the node plane `i` splits are nodes `2i + 1` (negative) and `2i + 2` (positive).
struct Tree {
    nodes: Vec<Node>,
    /// For each plane, the node it split.
    split: Vec<usize>,
}

impl Tree {
    fn new(planes: &[Plane]) -> Tree {
        let mut nodes = vec![Node::Leaf];
        let mut split = Vec::with_capacity(planes.len());
        for (i, plane) in planes.iter().enumerate() {
            let mut at = 0;
            while let Node::Inner { plane: p, neg, pos } = nodes[at] {
                at = if planes[p].signed_distance(plane.point) < 0.0 {
                    neg
                } else {
                    pos
                };
            }
            let neg = nodes.len();
            nodes.extend([Node::Leaf, Node::Leaf]);
            nodes[at] = Node::Inner {
                plane: i,
                neg,
                pos: neg + 1,
            };
            split.push(at);
        }
        Tree { nodes, split }
    }

    /// Leaves left to right, each with its path from the root: (plane, positive side).
    /// Piece numbers follow this order, not the insertion order.
    fn leaves(&self) -> Vec<(usize, Vec<(usize, bool)>)> {
        let mut leaves = Vec::new();
        let mut stack = vec![(0, Vec::new())];
        while let Some((n, path)) = stack.pop() {
            match self.nodes[n] {
                Node::Leaf => leaves.push((n, path)),
                Node::Inner { plane, neg, pos } => {
                    let mut right = path.clone();
                    right.push((plane, true));
                    let mut left = path;
                    left.push((plane, false));
                    stack.push((pos, right));
                    stack.push((neg, left));
                }
            }
        }
        leaves
    }
}

/// The leaves of the tree `planes` build, left to right, each as its path from the
/// root: (plane index, whether the cell lies on the plane's positive side).
///
/// A leaf's content depends only on this path, which is what lets the objective
/// memoise cells; [`apply_cuts`] lists its pieces in the same order.
pub(crate) fn leaf_paths(planes: &[Plane]) -> Vec<Vec<(usize, bool)>> {
    Tree::new(planes)
        .leaves()
        .into_iter()
        .map(|(_, path)| path)
        .collect()
}

/// The meshes of one cell cut by a plane.
pub(crate) struct CellSplit {
    /// The meshes on the negative and on the positive side.
    pub sides: [Vec<Mesh>; 2],
    /// For each side, whether each of its meshes is one connected piece.
    pub connected: [bool; 2],
    /// Whether the plane split any material.
    pub cut: bool,
}

/// The meshes of one cell cut by `plane`. `diagonal` is the model's, for dropping
/// specks; `connected` says that every mesh is one connected piece, as the pieces of a
/// cut are (a mesh the plane misses goes to its side as it is, connected or not).
///
/// Takes each mesh as a `Cow` so that a mesh wholly on one side is moved, not copied,
/// when the caller owns it.
pub(crate) fn split_cell<'a>(
    meshes: impl IntoIterator<Item = Cow<'a, Mesh>>,
    connected: bool,
    plane: &Plane,
    tag: u32,
    snap: f64,
    diagonal: f64,
) -> Result<CellSplit, SplitError> {
    let mut out = CellSplit {
        sides: Default::default(),
        connected: [true; 2],
        cut: false,
    };
    let [negs, poss] = &mut out.sides;
    for m in meshes {
        match split_whole(&m, plane, tag, snap)? {
            // Telling the pieces apart cost more than the split itself: skipped where
            // the section shows there is one on each side.
            (Split::Both { negative, positive }, true) if connected => {
                out.cut = true;
                negs.push(negative);
                poss.push(positive);
            }
            (Split::Both { negative, positive }, _) => {
                out.cut = true;
                negs.extend(solid_components(negative, diagonal));
                poss.extend(solid_components(positive, diagonal));
            }
            (Split::Negative, _) => {
                negs.push(m.into_owned());
                out.connected[0] &= connected;
            }
            (Split::Positive, _) => {
                poss.push(m.into_owned());
                out.connected[1] &= connected;
            }
        }
    }
    Ok(out)
}

/// Inserts the planes in order into a BSP tree and cuts `mesh` by it.
///
/// Each plane after the first descends the tree by the side of its point against each
/// node's plane (negative → left) and splits the leaf cell it lands in; cells are
/// convex, so no mesh test is needed to place it. Cap faces of plane `i` are tagged
/// `FaceOrigin::Cap(i)`. `snap` is the split's snapping distance.
pub fn apply_cuts(mesh: &Mesh, planes: &[Plane], snap: f64) -> Result<Applied, SplitError> {
    let connected = !planes.is_empty() && is_connected(mesh);
    apply_cuts_to(mesh, connected, planes, snap)
}

/// [`apply_cuts`] on a mesh known to be one connected piece, or not.
pub(crate) fn apply_cuts_to(
    mesh: &Mesh,
    connected: bool,
    planes: &[Plane],
    snap: f64,
) -> Result<Applied, SplitError> {
    let diagonal = mesh.aabb().map_or(0.0, |b| b.diagonal());
    let tree = Tree::new(planes);
    let mut cells: Vec<Vec<Mesh>> = vec![Vec::new(); tree.nodes.len()];
    let mut whole = vec![false; tree.nodes.len()];
    cells[0].push(mesh.clone());
    whole[0] = connected;
    let mut effective = Vec::with_capacity(planes.len());
    for (i, (plane, &at)) in planes.iter().zip(&tree.split).enumerate() {
        let meshes = std::mem::take(&mut cells[at]);
        let CellSplit {
            sides: [negs, poss],
            connected,
            cut,
        } = split_cell(
            meshes.into_iter().map(Cow::Owned),
            whole[at],
            plane,
            i as u32,
            snap,
            diagonal,
        )?;
        effective.push(cut);
        cells[2 * i + 1] = negs;
        cells[2 * i + 2] = poss;
        [whole[2 * i + 1], whole[2 * i + 2]] = connected;
    }
    let pieces = tree
        .leaves()
        .into_iter()
        .flat_map(|(n, _)| std::mem::take(&mut cells[n]))
        .collect();
    Ok(Applied { pieces, effective })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{FaceOrigin, check_closed};
    use glam::DVec3;

    fn cube() -> Mesh {
        crate::mesh::cuboid(DVec3::ZERO, DVec3::ONE)
    }

    fn plane(p: [f64; 3], n: [f64; 3]) -> Plane {
        Plane::new(DVec3::from(p), DVec3::from(n)).unwrap()
    }

    #[test]
    fn second_cut_splits_only_the_cell_its_point_is_in() {
        // x = 0.5, then y = 0.5 with its point in the x > 0.5 cell: three pieces.
        let planes = [
            plane([0.5, 0.5, 0.5], [1., 0., 0.]),
            plane([0.8, 0.5, 0.5], [0., 1., 0.]),
        ];
        let a = apply_cuts(&cube(), &planes, 1e-9).unwrap();
        assert_eq!(a.pieces.len(), 3);
        assert_eq!(a.effective, vec![true, true]);
        let vols: Vec<f64> = a.pieces.iter().map(|m| m.signed_volume()).collect();
        assert!((vols[0] - 0.5).abs() < 1e-12 && (vols[1] - 0.25).abs() < 1e-12);
        for p in &a.pieces {
            check_closed(p).unwrap();
        }
        // The second cut's caps are on the right-hand pieces only.
        assert!(!a.pieces[0].origins().contains(&FaceOrigin::Cap(1)));
        assert!(a.pieces[1].origins().contains(&FaceOrigin::Cap(1)));
    }

    #[test]
    fn a_cut_outside_the_material_of_its_cell_is_inert() {
        // The second plane's point lies in the x > 0.5 cell, but the plane z = 2 misses
        // the material there.
        let planes = [
            plane([0.5, 0.5, 0.5], [1., 0., 0.]),
            plane([0.7, 0.5, 2.0], [0., 0., 1.]),
        ];
        let a = apply_cuts(&cube(), &planes, 1e-9).unwrap();
        assert_eq!(a.effective, vec![true, false]);
        assert_eq!(a.cut_count(), 1);
        assert_eq!(a.pieces.len(), 2);
    }

    /// Two unit cubes side by side, apart: one mesh of two pieces.
    fn two_cubes() -> Mesh {
        let other = crate::mesh::cuboid(DVec3::new(3., 0., 0.), DVec3::new(4., 1., 1.));
        crate::mesh::merged(cube(), other)
    }

    #[test]
    fn a_model_in_two_pieces_is_told_apart_where_a_cut_leaves_them() {
        // Each cut's section is one square, the kind of cut whose halves are not told
        // apart when the mesh cut is one piece: here the side holding the other cube
        // holds two, first straight below the root, then one cell down after a miss.
        let across_first = [plane([0.5, 0.5, 0.5], [1., 0., 0.])];
        let a = apply_cuts(&two_cubes(), &across_first, 1e-9).unwrap();
        assert_eq!(a.pieces.len(), 3);
        let after_a_miss = [
            plane([0.5, 0.5, 5.0], [0., 0., 1.]),
            plane([0.5, 0.5, 0.5], [1., 0., 0.]),
        ];
        let a = apply_cuts(&two_cubes(), &after_a_miss, 1e-9).unwrap();
        assert_eq!(a.effective, vec![false, true]);
        assert_eq!(a.pieces.len(), 3);
        for p in &a.pieces {
            check_closed(p).unwrap();
        }
    }

    #[test]
    fn no_cuts_leave_the_mesh_whole() {
        let a = apply_cuts(&cube(), &[], 1e-9).unwrap();
        assert_eq!(a.pieces.len(), 1);
        assert_eq!(a.cut_count(), 0);
    }
}
