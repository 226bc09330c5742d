//! Connected components: each one is a separate piece to print.

use super::Mesh;

/// Splits a mesh into its connected components (faces joined through shared vertices).
///
/// Components come out in the order of their first face, so the result is
/// deterministic.
pub fn connected_components(mesh: &Mesh) -> Vec<Mesh> {
    match component_labels(mesh) {
        None => single(mesh.clone()),
        Some((labels, count)) => gather(mesh, &labels, count),
    }
}

/// [`connected_components`] for an owned mesh: one component costs no copy.
pub fn into_components(mesh: Mesh) -> Vec<Mesh> {
    match component_labels(&mesh) {
        None => single(mesh),
        Some((labels, count)) => gather(&mesh, &labels, count),
    }
}

/// [`into_components`] without the components that hold no material: closed shells of
/// negative or vanishing volume, which only a surface that passes through itself can
/// leave behind when cut (a speck of an inverted pocket). `diagonal` is the size of
/// the model the pieces come from.
pub fn solid_components(mesh: Mesh, diagonal: f64) -> Vec<Mesh> {
    let speck = 1e-12 * diagonal.powi(3);
    let mut parts = into_components(mesh);
    if parts.len() > 1 {
        parts.retain(|p| p.signed_volume() > speck);
    }
    parts
}

/// Whether `mesh` is at most one connected piece.
pub(crate) fn is_connected(mesh: &Mesh) -> bool {
    component_labels(mesh).is_none()
}

fn single(mesh: Mesh) -> Vec<Mesh> {
    if mesh.is_empty() {
        Vec::new()
    } else {
        vec![mesh]
    }
}

/// The component of each face and the number of components, or `None` for at most one.
fn component_labels(mesh: &Mesh) -> Option<(Vec<u32>, u32)> {
    let nv = mesh.vertices().len();
    let mut parent: Vec<u32> = (0..nv as u32).collect();
    for f in mesh.faces() {
        // Corners with one parent are one set already: after the first faces of a
        // region, most faces are, and the finds (with their path halving) were most
        // of the cost.
        let p0 = parent[f[0] as usize];
        if parent[f[1] as usize] == p0 && parent[f[2] as usize] == p0 {
            continue;
        }
        // Three finds per face rather than four: the root of the first union is known.
        let (r0, r1) = (find(&mut parent, f[0]), find(&mut parent, f[1]));
        let r = link(&mut parent, r0, r1);
        let r2 = find(&mut parent, f[2]);
        link(&mut parent, r, r2);
    }
    // Most meshes asked are one piece: told by counting roots (one pass over the
    // vertices, not another over the faces). An unused vertex is a root of its own, so
    // more than one root only means "count properly".
    (0..nv as u32).filter(|&v| parent[v as usize] == v).nth(1)?;
    // Number the components by first appearance.
    let mut label = vec![u32::MAX; nv];
    let mut count = 0u32;
    let mut face_label = Vec::with_capacity(mesh.face_count());
    for f in mesh.faces() {
        let root = find(&mut parent, f[0]) as usize;
        if label[root] == u32::MAX {
            label[root] = count;
            count += 1;
        }
        face_label.push(label[root]);
    }
    (count > 1).then_some((face_label, count))
}

fn gather(mesh: &Mesh, face_label: &[u32], count: u32) -> Vec<Mesh> {
    let nv = mesh.vertices().len();
    // Sized from each component's face count (a closed one has about half as many
    // vertices), so that none regrows face by face.
    let mut sizes = vec![0usize; count as usize];
    for &l in face_label {
        sizes[l as usize] += 1;
    }
    let mut parts: Vec<(Vec<_>, Vec<_>, Vec<_>)> = sizes
        .iter()
        .map(|&n| {
            (
                Vec::with_capacity(n / 2 + 2),
                Vec::with_capacity(n),
                Vec::with_capacity(n),
            )
        })
        .collect();
    let mut local = vec![u32::MAX; nv];
    for (fi, (f, &l)) in mesh.faces().iter().zip(face_label).enumerate() {
        let (verts, faces, origins) = &mut parts[l as usize];
        // A loop, not `f.map(…)`: rustc left that closure a call per corner.
        let mut t = *f;
        for v in &mut t {
            let slot = &mut local[*v as usize];
            if *slot == u32::MAX {
                *slot = verts.len() as u32;
                verts.push(mesh.vertices()[*v as usize]);
            }
            *v = *slot;
        }
        faces.push(t);
        origins.push(mesh.origins()[fi]);
    }
    // Each vertex belongs to one component: its mark goes to its number there.
    let mut marks: Option<Vec<Vec<bool>>> = mesh.enclosed_vertices().map(|enclosed| {
        let mut marks: Vec<Vec<bool>> = parts.iter().map(|p| vec![false; p.0.len()]).collect();
        for (f, &l) in mesh.faces().iter().zip(face_label) {
            for &v in f {
                marks[l as usize][local[v as usize] as usize] = enclosed[v as usize];
            }
        }
        marks
    });
    parts
        .into_iter()
        .enumerate()
        .map(|(l, (v, f, o))| {
            let enclosed = marks.as_mut().map(|m| std::mem::take(&mut m[l]));
            Mesh::from_parts_unchecked(v, f, o).with_enclosed(enclosed)
        })
        .collect()
}

/// Disjoint sets of the numbers below a bound, joined one pair at a time: for telling
/// whether parts known apart make one connected solid.
pub(crate) struct Sets(Vec<u32>);

impl Sets {
    /// `n` sets of one number each.
    pub(crate) fn new(n: usize) -> Sets {
        Sets((0..n as u32).collect())
    }

    /// Joins the sets of `a` and `b`.
    pub(crate) fn join(&mut self, a: u32, b: u32) {
        let (ra, rb) = (find(&mut self.0, a), find(&mut self.0, b));
        link(&mut self.0, ra, rb);
    }

    /// The set of `a`, named by its smallest number.
    pub(crate) fn root(&mut self, a: u32) -> u32 {
        find(&mut self.0, a)
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

/// Joins the trees of roots `ra` and `rb`; returns the root of the union.
fn link(parent: &mut [u32], ra: u32, rb: u32) -> u32 {
    // Smaller root wins so labels do not depend on visiting order.
    let (lo, hi) = (ra.min(rb), ra.max(rb));
    parent[hi as usize] = lo;
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::trimesh::tests::{cuboid, merged};
    use glam::DVec3;

    #[test]
    fn two_disjoint_boxes_are_two_components() {
        let a = cuboid(DVec3::ZERO, DVec3::ONE);
        let b = cuboid(DVec3::splat(3.0), DVec3::splat(5.0));
        let parts = connected_components(&merged(a, b));
        assert_eq!(parts.len(), 2);
        assert!((parts[0].signed_volume() - 1.0).abs() < 1e-12);
        assert!((parts[1].signed_volume() - 8.0).abs() < 1e-12);
        for p in &parts {
            assert!(crate::mesh::check_closed(p).is_ok());
        }
    }

    /// Faces of several boxes interleaved and vertices shuffled, so that the union-find
    /// meets corners whose sets are not yet joined in every order: each box must still
    /// come out whole, and a single box as one piece.
    #[test]
    fn interleaved_boxes_are_separated_whole() {
        let boxes = 5u32;
        let (mut v, mut f) = (Vec::new(), Vec::new());
        for b in 0..boxes {
            let lo = DVec3::splat(3.0 * b as f64);
            let (bv, bf, _) = cuboid(lo, lo + DVec3::ONE).into_parts();
            let off = v.len() as u32;
            v.extend(bv);
            f.push(bf.iter().map(|t| t.map(|i| i + off)).collect::<Vec<_>>());
        }
        // Round-robin over the boxes' faces, each face's corners rotated a different way.
        let faces: Vec<[u32; 3]> = (0..f[0].len())
            .flat_map(|i| f.iter().map(move |bf| bf[i]))
            .enumerate()
            .map(|(k, t)| [t[k % 3], t[(k + 1) % 3], t[(k + 2) % 3]])
            .collect();
        // Vertex ids shuffled by a multiplicative permutation (37 is prime to 40).
        let n = v.len() as u32;
        let perm = |i: u32| (i * 37 + 11) % n;
        let mut shuffled = vec![DVec3::ZERO; v.len()];
        for (i, p) in v.iter().enumerate() {
            shuffled[perm(i as u32) as usize] = *p;
        }
        let faces: Vec<[u32; 3]> = faces.iter().map(|t| t.map(perm)).collect();
        let parts = connected_components(&Mesh::new(shuffled, faces).unwrap());
        assert_eq!(parts.len(), boxes as usize);
        for p in &parts {
            assert_eq!(p.face_count(), 12);
            assert!((p.signed_volume() - 1.0).abs() < 1e-12);
        }
        let one = cuboid(DVec3::ZERO, DVec3::ONE);
        assert_eq!(connected_components(&one).len(), 1);
    }

    /// A face that brings one new corner beside two joined ones, the new corner then
    /// leading faces of its own: only a union of all three corners of the first keeps
    /// the two together.
    #[test]
    fn a_corner_joined_once_stays_joined() {
        let v: Vec<DVec3> = (0..12)
            .map(|i| DVec3::new(i as f64, (i * i % 5) as f64, (i % 3) as f64))
            .collect();
        let one = [[0, 1, 2], [1, 2, 3], [3, 4, 5]];
        let two = one.map(|t| t.map(|i| i + 6));
        let faces = one.into_iter().chain(two).collect();
        let parts = connected_components(&Mesh::new(v, faces).unwrap());
        assert_eq!(parts.len(), 2);
        assert!(parts.iter().all(|p| p.face_count() == 3));
    }
}
