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
    if (0..nv as u32)
        .filter(|&v| parent[v as usize] == v)
        .nth(1)
        .is_none()
    {
        return None;
    }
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
    let mut parts: Vec<(Vec<_>, Vec<_>, Vec<_>)> = (0..count)
        .map(|_| (Vec::new(), Vec::new(), Vec::new()))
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
    parts
        .into_iter()
        .map(|(v, f, o)| Mesh::from_parts_unchecked(v, f, o))
        .collect()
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
    use crate::mesh::trimesh::tests::cuboid;
    use glam::DVec3;

    #[test]
    fn two_disjoint_boxes_are_two_components() {
        let a = cuboid(DVec3::ZERO, DVec3::ONE);
        let b = cuboid(DVec3::splat(3.0), DVec3::splat(5.0));
        let (mut v, mut f, _) = a.into_parts();
        let off = v.len() as u32;
        let (bv, bf, _) = b.into_parts();
        v.extend(bv);
        f.extend(bf.iter().map(|t| t.map(|i| i + off)));
        let parts = connected_components(&Mesh::new(v, f).unwrap());
        assert_eq!(parts.len(), 2);
        assert!((parts[0].signed_volume() - 1.0).abs() < 1e-12);
        assert!((parts[1].signed_volume() - 8.0).abs() < 1e-12);
        for p in &parts {
            assert!(crate::mesh::check_closed(p).is_ok());
        }
    }
}
