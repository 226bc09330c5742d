//! Reading a 3MF package: its core model part (and the parts its components point to,
//! as Bambu Studio and OrcaSlicer write them), each build item flattened into one
//! triangle list in millimetres.
//!
//! Written on `zip` and `quick-xml` rather than a 3MF crate: the reader must bound how
//! far each part inflates (a zip bomb's declared size can lie, so the bytes read are
//! counted), stream the XML instead of holding it (a large model part is gigabytes of
//! text), and say which part and which object is wrong.

use std::collections::HashMap;
use std::io::{BufReader, Cursor};

use glam::{DMat3, DVec3};
use quick_xml::events::{BytesStart, Event};
use quick_xml::name::ResolveResult;
use zip::ZipArchive;

use super::archive::{find, open_limited, read_limited};
use super::{CORE_NS, Limits, MODEL_REL_TYPE, ThreeMfError};

/// One build item: an object placed on the build plate, its components flattened.
#[derive(Clone, Debug, PartialEq)]
pub struct Item {
    /// The object's name, or `object N` when it has none.
    pub name: String,
    /// Corners (mm), already placed by the item's and its components' transforms.
    pub vertices: Vec<DVec3>,
    /// Triangles, by corner index.
    pub faces: Vec<[u32; 3]>,
}

/// An affine map as 3MF writes it: `p' = linear · p + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Transform {
    linear: DMat3,
    translation: DVec3,
}

impl Transform {
    const IDENTITY: Transform = Transform {
        linear: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// `self` after `inner`: applying the result is applying `inner`, then `self`.
    fn after(self, inner: Transform) -> Transform {
        Transform {
            linear: self.linear * inner.linear,
            translation: self.linear * inner.translation + self.translation,
        }
    }

    fn apply(&self, p: DVec3) -> DVec3 {
        self.linear * p + self.translation
    }
}

/// What an object is made of.
#[derive(Debug)]
enum Body {
    Mesh {
        vertices: Vec<DVec3>,
        faces: Vec<[u32; 3]>,
    },
    Components(Vec<Reference>),
}

/// A component or a build item: an object, in a part, placed by a transform.
#[derive(Clone, Debug)]
struct Reference {
    part: String,
    id: u32,
    transform: Transform,
}

#[derive(Debug)]
struct Object {
    name: Option<String>,
    body: Body,
}

/// One model part, read.
#[derive(Debug, Default)]
struct Part {
    scale: f64,
    objects: HashMap<u32, Object>,
    build: Vec<Reference>,
}

/// Reads every build item of the 3MF package in `bytes`.
pub fn read_items(bytes: &[u8], limits: &Limits) -> Result<Vec<Item>, ThreeMfError> {
    let mut zip =
        ZipArchive::new(Cursor::new(bytes)).map_err(|e| ThreeMfError::NotZip(e.to_string()))?;
    let root = root_part(&mut zip, limits)?;
    let mut package = Package {
        zip,
        parts: HashMap::new(),
        limits: *limits,
        triangles_left: limits.max_triangles,
        vertices_left: limits.max_triangles,
    };
    package.load(&root)?;
    let root_part = &package.parts[&root];
    let (scale, build) = (root_part.scale, root_part.build.clone());
    if build.is_empty() {
        return Err(ThreeMfError::EmptyBuild);
    }
    let mut items = Vec::with_capacity(build.len());
    for item in &build {
        let mut out = Item {
            name: String::new(),
            vertices: Vec::new(),
            faces: Vec::new(),
        };
        package.flatten(item, item.transform, &mut Vec::new(), &mut out)?;
        let object = &package.parts[&item.part].objects[&item.id];
        out.name = object
            .name
            .clone()
            .filter(|n| !n.trim().is_empty())
            .unwrap_or_else(|| format!("object {}", item.id));
        if scale != 1.0 {
            for v in &mut out.vertices {
                *v *= scale;
            }
        }
        items.push(out);
    }
    Ok(items)
}

/// A package being read: its archive, the parts read so far, and what the build may
/// still place (components can repeat an object any number of times).
struct Package<'a> {
    zip: ZipArchive<Cursor<&'a [u8]>>,
    parts: HashMap<String, Part>,
    limits: Limits,
    triangles_left: u64,
    vertices_left: u64,
}

impl Package<'_> {
    /// Reads the part `name` unless it was read before.
    fn load(&mut self, name: &str) -> Result<(), ThreeMfError> {
        if !self.parts.contains_key(name) {
            let part = read_part(&mut self.zip, name, &self.limits)?;
            self.parts.insert(name.to_owned(), part);
        }
        Ok(())
    }

    /// Appends the triangles of the object `r` names, placed by `to_world`; `stack`
    /// holds the objects whose components led here.
    fn flatten(
        &mut self,
        r: &Reference,
        to_world: Transform,
        stack: &mut Vec<(String, u32)>,
        out: &mut Item,
    ) -> Result<(), ThreeMfError> {
        self.load(&r.part)?;
        let key = (r.part.clone(), r.id);
        if stack.contains(&key) {
            return Err(ThreeMfError::Cycle {
                part: r.part.clone(),
                id: r.id,
            });
        }
        let Some(object) = self.parts[&r.part].objects.get(&r.id) else {
            return Err(ThreeMfError::MissingObject {
                part: r.part.clone(),
                id: r.id,
            });
        };
        let components = match &object.body {
            Body::Components(components) => components.clone(),
            Body::Mesh { vertices, faces } => {
                let too_many = ThreeMfError::TooManyTriangles {
                    limit: self.limits.max_triangles,
                };
                let (nv, nf) = (vertices.len() as u64, faces.len() as u64);
                if nf > self.triangles_left || nv > self.vertices_left {
                    return Err(too_many);
                }
                self.triangles_left -= nf;
                self.vertices_left -= nv;
                let base = u32::try_from(out.vertices.len()).map_err(|_| too_many)?;
                // Not through the identity: −0 + 0 is +0, and the corners must come
                // out as they were written.
                if to_world == Transform::IDENTITY {
                    out.vertices.extend_from_slice(vertices);
                } else {
                    out.vertices
                        .extend(vertices.iter().map(|&v| to_world.apply(v)));
                }
                // A mirroring transform turns the winding inside out; turning each
                // triangle keeps the surface facing outward.
                let mirrored = to_world.linear.determinant() < 0.0;
                out.faces.extend(faces.iter().map(|&[a, b, c]| {
                    if mirrored {
                        [a + base, c + base, b + base]
                    } else {
                        [a + base, b + base, c + base]
                    }
                }));
                return Ok(());
            }
        };
        stack.push(key);
        for c in &components {
            self.flatten(c, to_world.after(c.transform), stack, out)?;
        }
        stack.pop();
        Ok(())
    }
}

/// The model part the package's relationships name, or the conventional one.
fn root_part(zip: &mut ZipArchive<Cursor<&[u8]>>, limits: &Limits) -> Result<String, ThreeMfError> {
    const RELS: &str = "_rels/.rels";
    if let Some(index) = find(zip, RELS) {
        let text = read_limited(zip, index, RELS, limits)?;
        let mut reader = quick_xml::Reader::from_reader(&text[..]);
        let mut buf = Vec::new();
        loop {
            match reader.read_event_into(&mut buf) {
                Ok(Event::Start(e) | Event::Empty(e))
                    if e.local_name().as_ref() == "Relationship" =>
                {
                    let kind = attr(&e, "Type", RELS)?;
                    let target = attr(&e, "Target", RELS)?;
                    if let (Some(kind), Some(target)) = (kind, target)
                        && kind == MODEL_REL_TYPE
                    {
                        return Ok(target.trim_start_matches('/').to_owned());
                    }
                }
                Ok(Event::Eof) => break,
                Ok(_) => {}
                Err(e) => return Err(xml_error(RELS, reader.buffer_position(), e)),
            }
            buf.clear();
        }
    }
    Ok("3D/3dmodel.model".to_owned())
}

/// Reads one model part: its unit, objects and build.
fn read_part(
    zip: &mut ZipArchive<Cursor<&[u8]>>,
    name: &str,
    limits: &Limits,
) -> Result<Part, ThreeMfError> {
    let Some(index) = find(zip, name) else {
        return Err(ThreeMfError::NoModelPart(name.to_owned()));
    };
    open_limited(zip, index, name, limits, |r| {
        Ok(parse_part(BufReader::new(r), name))
    })?
}

/// Where in an object's content the reader is.
#[derive(Debug)]
struct Open {
    id: u32,
    name: Option<String>,
    kind_model: bool,
    vertices: Vec<DVec3>,
    faces: Vec<[u32; 3]>,
    components: Vec<Reference>,
}

fn parse_part(input: impl std::io::BufRead, part: &str) -> Result<Part, ThreeMfError> {
    let invalid = |what: String| ThreeMfError::Invalid {
        part: part.to_owned(),
        what,
    };
    let mut reader = quick_xml::NsReader::from_reader(input);
    let mut buf = Vec::new();
    let mut result = Part {
        scale: 1.0,
        ..Part::default()
    };
    let mut seen_model = false;
    let mut open: Option<Open> = None;
    // quick-xml streams: a part cut off inside an element reaches its end quietly.
    let mut depth = 0usize;
    loop {
        let at = reader.buffer_position();
        let (ns, event) = reader
            .read_resolved_event_into(&mut buf)
            .map_err(|e| xml_error(part, at, e))?;
        // Only the core namespace: the slice extension, say, has its own 2D `vertex`.
        let core = match ns {
            ResolveResult::Bound(ns) => ns.as_ref() == CORE_NS,
            ResolveResult::Unbound => true,
            ResolveResult::Unknown(_) => false,
        };
        match &event {
            Event::Start(_) => depth += 1,
            Event::End(_) => depth = depth.saturating_sub(1),
            Event::Eof if depth > 0 => {
                return Err(ThreeMfError::Xml {
                    part: part.to_owned(),
                    offset: Some(reader.buffer_position()),
                    reason: format!("the part ends inside {depth} unclosed elements"),
                });
            }
            _ => {}
        }
        match event {
            Event::Start(e) | Event::Empty(e) if core => {
                let element = e.local_name();
                match element.as_ref() {
                    "model" => {
                        seen_model = true;
                        if let Some(unit) = attr(&e, "unit", part)? {
                            result.scale = unit_scale(&unit)
                                .ok_or_else(|| invalid(format!("unknown unit \"{unit}\"")))?;
                        }
                    }
                    "object" => {
                        let id = required_id(&e, "id", part, "an object")?;
                        if result.objects.contains_key(&id) {
                            return Err(invalid(format!("object {id} is defined twice")));
                        }
                        let kind = attr(&e, "type", part)?;
                        open = Some(Open {
                            id,
                            name: attr(&e, "name", part)?,
                            // Support meshes and surfaces are not solids to cut.
                            kind_model: kind.as_deref().is_none_or(|k| k == "model"),
                            vertices: Vec::new(),
                            faces: Vec::new(),
                            components: Vec::new(),
                        });
                    }
                    "vertex" => {
                        let Some(o) = open.as_mut() else {
                            return Err(invalid("a vertex outside an object".to_owned()));
                        };
                        let k = o.vertices.len();
                        let mut xyz = [0.0; 3];
                        for (c, key) in xyz.iter_mut().zip(["x", "y", "z"]) {
                            *c = attr(&e, key, part)?
                                .and_then(|t| t.trim().parse::<f64>().ok())
                                .filter(|c| c.is_finite())
                                .ok_or_else(|| {
                                    invalid(format!(
                                        "vertex {k} of object {} has no finite {}",
                                        o.id, key
                                    ))
                                })?;
                        }
                        o.vertices.push(DVec3::from_array(xyz));
                    }
                    "triangle" => {
                        let Some(o) = open.as_mut() else {
                            return Err(invalid("a triangle outside an object".to_owned()));
                        };
                        let k = o.faces.len();
                        let mut abc = [0u32; 3];
                        for (c, key) in abc.iter_mut().zip(["v1", "v2", "v3"]) {
                            *c = attr(&e, key, part)?
                                .and_then(|t| t.trim().parse::<u32>().ok())
                                .ok_or_else(|| {
                                    invalid(format!(
                                        "triangle {k} of object {} has no vertex index {}",
                                        o.id, key
                                    ))
                                })?;
                        }
                        o.faces.push(abc);
                    }
                    "component" => {
                        let Some(o) = open.as_mut() else {
                            return Err(invalid("a component outside an object".to_owned()));
                        };
                        o.components.push(reference(&e, part)?);
                    }
                    "item" => result.build.push(reference(&e, part)?),
                    _ => {}
                }
            }
            Event::End(e) if core && e.local_name().as_ref() == "object" => {
                if let Some(o) = open.take() {
                    let object = finish(o, part)?;
                    if let Some((id, object)) = object {
                        result.objects.insert(id, object);
                    }
                }
            }
            Event::Eof => break,
            _ => {}
        }
        buf.clear();
    }
    if !seen_model {
        return Err(invalid("it has no <model> element".to_owned()));
    }
    // An `<object .../>` with no content never sees its end tag.
    if let Some(o) = open.take()
        && let Some((id, object)) = finish(o, part)?
    {
        result.objects.insert(id, object);
    }
    Ok(result)
}

/// The object an `<object>` element described, checked; `None` for one that is not a
/// solid to cut (a support or surface mesh).
fn finish(o: Open, part: &str) -> Result<Option<(u32, Object)>, ThreeMfError> {
    if !o.kind_model {
        return Ok(None);
    }
    let n = o.vertices.len();
    if let Some((k, _)) = o
        .faces
        .iter()
        .enumerate()
        .find(|(_, f)| f.iter().any(|&v| v as usize >= n))
    {
        return Err(ThreeMfError::Invalid {
            part: part.to_owned(),
            what: format!(
                "triangle {k} of object {} refers to a vertex it does not have ({n} vertices)",
                o.id
            ),
        });
    }
    let body = if o.components.is_empty() {
        Body::Mesh {
            vertices: o.vertices,
            faces: o.faces,
        }
    } else {
        Body::Components(o.components)
    };
    Ok(Some((o.id, Object { name: o.name, body })))
}

/// A component's or build item's object, part and transform.
fn reference(e: &BytesStart<'_>, part: &str) -> Result<Reference, ThreeMfError> {
    let id = required_id(e, "objectid", part, "a component or build item")?;
    // The production extension's `p:path` names another model part.
    let path = e
        .attributes()
        .flatten()
        .find(|a| a.key.local_name().as_ref() == "path")
        .map(|a| a.value.trim_start_matches('/').to_owned());
    let transform = match attr(e, "transform", part)? {
        None => Transform::IDENTITY,
        Some(text) => parse_transform(&text).ok_or_else(|| ThreeMfError::Invalid {
            part: part.to_owned(),
            what: format!("object {id} is placed by a bad transform \"{text}\""),
        })?,
    };
    Ok(Reference {
        part: path.unwrap_or_else(|| part.to_owned()),
        id,
        transform,
    })
}

/// Twelve numbers, the 3MF order: the three rows of the linear part, then the
/// translation (a point is a row vector multiplied from the left).
fn parse_transform(text: &str) -> Option<Transform> {
    let m: Vec<f64> = text
        .split_ascii_whitespace()
        .map(|t| t.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()?;
    let m: [f64; 12] = m.try_into().ok()?;
    Some(Transform {
        linear: DMat3::from_cols_array(&[m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]]),
        translation: DVec3::new(m[9], m[10], m[11]),
    })
}

/// Millimetres per unit of the model's `unit` attribute.
fn unit_scale(unit: &str) -> Option<f64> {
    Some(match unit {
        "micron" => 0.001,
        "millimeter" => 1.0,
        "centimeter" => 10.0,
        "inch" => 25.4,
        "foot" => 304.8,
        "meter" => 1000.0,
        _ => return None,
    })
}

fn required_id(e: &BytesStart<'_>, key: &str, part: &str, what: &str) -> Result<u32, ThreeMfError> {
    attr(e, key, part)?
        .and_then(|t| t.trim().parse::<u32>().ok())
        .ok_or_else(|| ThreeMfError::Invalid {
            part: part.to_owned(),
            what: format!("{what} has no valid {key}"),
        })
}

/// An attribute's unescaped value, by its local name.
fn attr(e: &BytesStart<'_>, key: &str, part: &str) -> Result<Option<String>, ThreeMfError> {
    for a in e.attributes() {
        let a = a.map_err(|err| ThreeMfError::Xml {
            part: part.to_owned(),
            offset: None,
            reason: err.to_string(),
        })?;
        if a.key.local_name().as_ref() == key {
            let value = a
                .normalized_value(quick_xml::XmlVersion::Implicit1_0)
                .map_err(|err| ThreeMfError::Xml {
                    part: part.to_owned(),
                    offset: None,
                    reason: err.to_string(),
                })?;
            return Ok(Some(value.into_owned()));
        }
    }
    Ok(None)
}

fn xml_error(part: &str, offset: u64, e: quick_xml::Error) -> ThreeMfError {
    ThreeMfError::Xml {
        part: part.to_owned(),
        offset: Some(offset),
        reason: e.to_string(),
    }
}
