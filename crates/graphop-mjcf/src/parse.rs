//! Reading MJCF: XML, `include` expansion confined to the model's folder, the typed tree,
//! and the structural checks (unique names, known classes, actuator targets).

use std::collections::{HashMap, HashSet};
use std::path::{Component, Path, PathBuf};

use crate::error::{Location, MjcfError};
use crate::tree::{
    ActuatorChild, Body, BodyChild, DefaultChild, DefaultClass, Mjcf, Section, child_paths,
    mjcf_from_xml, mjcf_to_xml,
};
use crate::xml::{Budget, XmlElement, parse_xml_within, write_xml};

/// Deepest include nesting accepted.
const MAX_INCLUDE_DEPTH: usize = 16;

/// Largest model file (or included file) read, in bytes. MuJoCo has no such limit; this
/// one keeps a hostile file from exhausting memory before the element limit
/// ([`crate::xml::MAX_ELEMENTS`]) can apply. 100,000 geoms take about 2 MB.
pub const MAX_FILE_BYTES: u64 = 32 << 20;

/// Reads a model or included file as text: only a regular file (following symlinks), so
/// that a FIFO, a device or a directory is refused at once instead of blocking or
/// streaming forever, and at most [`MAX_FILE_BYTES`].
fn read_model_file(path: &Path) -> Result<String, MjcfError> {
    use std::io::Read as _;
    let io = |source: std::io::Error| MjcfError::Io {
        path: path.to_path_buf(),
        source,
    };
    let too_large = || {
        io(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than the limit of {MAX_FILE_BYTES} bytes"),
        ))
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(io(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file (a directory, FIFO, socket or device)",
        )));
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(too_large());
    }
    let mut text = String::new();
    std::fs::File::open(path)
        .map_err(io)?
        .take(MAX_FILE_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(io)?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(too_large());
    }
    Ok(text)
}

impl Mjcf {
    /// Parses a model from text. An `include` is refused (the text has no folder).
    pub fn parse_str(text: &str) -> Result<Self, MjcfError> {
        Self::parse_with(text, None, None)
    }

    /// Parses a model from text whose includes resolve inside `folder`.
    pub fn parse_str_in(text: &str, folder: &Path) -> Result<Self, MjcfError> {
        Self::parse_with(text, None, Some(folder))
    }

    /// Reads and parses a model file; includes resolve inside the file's folder.
    pub fn parse_file(path: &Path) -> Result<Self, MjcfError> {
        let text = read_model_file(path)?;
        let folder = path.parent().unwrap_or_else(|| Path::new("."));
        let folder = if folder.as_os_str().is_empty() {
            Path::new(".")
        } else {
            folder
        };
        Self::parse_with(&text, Some(path), Some(folder))
    }

    fn parse_with(
        text: &str,
        file: Option<&Path>,
        folder: Option<&Path>,
    ) -> Result<Self, MjcfError> {
        let mut budget = Budget::default();
        let mut root = parse_xml_within(text, file.map(Path::to_path_buf), &mut budget)?;
        let folder = match folder {
            Some(f) => Some(f.canonicalize().map_err(|source| MjcfError::Io {
                path: f.to_path_buf(),
                source,
            })?),
            None => None,
        };
        let mut stack: Vec<PathBuf> = Vec::new();
        if let Some(f) = file.and_then(|f| f.canonicalize().ok()) {
            stack.push(f);
        }
        if has_include(&root) {
            let mut within = Within {
                folder: folder.as_deref(),
                stack: &mut stack,
                budget: &mut budget,
            };
            expand_includes(&mut root, "", 1, &mut within)?;
        }
        let model = mjcf_from_xml(&root)?;
        validate(&model)?;
        Ok(model)
    }

    /// Writes the model as MJCF text. Deterministic: the same tree always gives the same
    /// bytes; numbers never edited keep their source text.
    pub fn to_mjcf_string(&self) -> String {
        write_xml(&mjcf_to_xml(self))
    }
}

fn has_include(element: &XmlElement) -> bool {
    element
        .children
        .iter()
        .any(|c| c.name == "include" || has_include(c))
}

/// What include expansion carries down the tree: the model's folder, the files being
/// expanded (for cycles) and the reader's element budget.
struct Within<'a> {
    folder: Option<&'a Path>,
    stack: &'a mut Vec<PathBuf>,
    budget: &'a mut Budget,
}

/// Replaces every `include` below `element` (at nesting `depth`, the root being 1) by the
/// children of the included file's root; the depth limit counts across files.
fn expand_includes(
    element: &mut XmlElement,
    path: &str,
    depth: usize,
    within: &mut Within<'_>,
) -> Result<(), MjcfError> {
    if !has_include(element) {
        return Ok(());
    }
    let paths = child_paths(path, &element.children);
    let children = std::mem::take(&mut element.children);
    for (mut child, child_path) in children.into_iter().zip(paths) {
        if child.name != "include" {
            expand_includes(&mut child, &child_path, depth + 1, within)?;
            element.children.push(child);
            continue;
        }
        let at = Location::new(&child.span, &child_path);
        let file = child
            .attrs
            .iter()
            .find(|(k, _)| k == "file")
            .map(|(_, v)| v.clone())
            .ok_or_else(|| MjcfError::Structure {
                at: at.clone(),
                message: "include without a `file` attribute".to_string(),
            })?;
        let refuse = |reason: &str| MjcfError::Include {
            at: at.clone(),
            file: file.clone(),
            reason: reason.to_string(),
        };
        let Some(folder) = within.folder else {
            return Err(refuse("the model was parsed from text and has no folder"));
        };
        let relative = Path::new(&file);
        if relative.is_absolute()
            || relative.components().any(|c| {
                matches!(
                    c,
                    Component::ParentDir | Component::RootDir | Component::Prefix(_)
                )
            })
        {
            return Err(refuse("the path leaves the model's folder"));
        }
        let target = folder.join(relative);
        let target = target.canonicalize().map_err(|source| MjcfError::Io {
            path: target.clone(),
            source,
        })?;
        if !target.starts_with(folder) {
            return Err(refuse("the path leaves the model's folder"));
        }
        if within.stack.contains(&target) {
            return Err(refuse("include cycle"));
        }
        if within.stack.len() >= MAX_INCLUDE_DEPTH {
            return Err(refuse("includes nested too deeply"));
        }
        let text = read_model_file(&target)?;
        // The included root's children take the include's place, at depth + 1; in their
        // own file they are at depth 2.
        within.budget.base_depth = depth.saturating_sub(1);
        let mut included = parse_xml_within(&text, Some(target.clone()), within.budget)?;
        if included.name != "mujoco" {
            return Err(MjcfError::Structure {
                at: Location::new(&included.span, ""),
                message: format!("included root is <{}>, expected <mujoco>", included.name),
            });
        }
        within.stack.push(target);
        expand_includes(&mut included, &child_path, depth, within)?;
        within.stack.pop();
        element.children.extend(included.children);
    }
    Ok(())
}

/// Names already taken per object kind.
#[derive(Default)]
struct Names {
    taken: HashMap<&'static str, HashSet<String>>,
}

impl Names {
    fn claim(
        &mut self,
        kind: &'static str,
        name: &str,
        at: impl FnOnce() -> Location,
    ) -> Result<(), MjcfError> {
        if self.taken.entry(kind).or_default().insert(name.to_string()) {
            Ok(())
        } else {
            Err(MjcfError::DuplicateName {
                at: at(),
                kind,
                name: name.to_string(),
            })
        }
    }

    fn has(&self, kind: &'static str, name: &str) -> bool {
        self.taken.get(kind).is_some_and(|s| s.contains(name))
    }
}

/// Default class names declared in the model (the top-level class is `main`).
pub(crate) fn class_name(class: &DefaultClass, top_level: bool) -> String {
    match &class.attrs.class {
        Some(a) => a.value().clone(),
        None if top_level => "main".to_string(),
        None => String::new(),
    }
}

fn collect_classes(
    class: &DefaultClass,
    path: &str,
    top_level: bool,
    names: &mut Names,
) -> Result<(), MjcfError> {
    let name = class_name(class, top_level);
    if name.is_empty() {
        return Err(MjcfError::Structure {
            at: Location::new(&class.span, path),
            message: "nested default without a `class` attribute".to_string(),
        });
    }
    names.claim("default class", &name, || Location::new(&class.span, path))?;
    for (i, child) in class.children.iter().enumerate() {
        if let DefaultChild::Class(c) = child {
            let child_path = format!(
                "{path}/default[{}]",
                c.attrs
                    .class
                    .as_ref()
                    .map_or_else(|| (i + 1).to_string(), |a| a.value().clone())
            );
            collect_classes(c, &child_path, false, names)?;
        }
    }
    Ok(())
}

fn check_class(
    class: Option<&str>,
    names: &Names,
    at: impl FnOnce() -> Location,
) -> Result<(), MjcfError> {
    match class {
        Some(c) if !names.has("default class", c) => Err(MjcfError::UnknownClass {
            at: at(),
            class: c.to_string(),
        }),
        _ => Ok(()),
    }
}

/// Path labels of a body's children, computed like the parser's.
fn body_child_paths(body: &Body, path: &str) -> Vec<String> {
    let labels: Vec<(String, Option<String>)> = body
        .children
        .iter()
        .map(|c| match c {
            BodyChild::Body(b) => (
                "body".to_string(),
                b.attrs.name.as_ref().map(|a| a.value().clone()),
            ),
            BodyChild::Geom(g) => (
                "geom".to_string(),
                g.attrs.name.as_ref().map(|a| a.value().clone()),
            ),
            BodyChild::Joint(j) => (
                "joint".to_string(),
                j.attrs.name.as_ref().map(|a| a.value().clone()),
            ),
            BodyChild::Inertial(_) => ("inertial".to_string(), None),
            BodyChild::Site(s) => (
                "site".to_string(),
                s.attrs.name.as_ref().map(|a| a.value().clone()),
            ),
            BodyChild::Camera(c) => (
                "camera".to_string(),
                c.attrs.name.as_ref().map(|a| a.value().clone()),
            ),
            BodyChild::Light(l) => (
                "light".to_string(),
                l.attrs.name.as_ref().map(|a| a.value().clone()),
            ),
            BodyChild::Raw(r) => (
                r.name.clone(),
                r.attrs
                    .iter()
                    .find(|(k, _)| k == "name")
                    .map(|(_, v)| v.clone()),
            ),
        })
        .collect();
    label_paths(path, &labels)
}

/// The element path of each child of an `<actuator>` section at `path` (by tag and name).
pub(crate) fn actuator_paths(section: &crate::tree::ActuatorSection, path: &str) -> Vec<String> {
    let labels: Vec<(String, Option<String>)> = section
        .children
        .iter()
        .map(|c| match c {
            ActuatorChild::Actuator(a) => (
                a.kind.keyword().to_string(),
                a.attrs.name.as_ref().map(|n| n.value().clone()),
            ),
            ActuatorChild::Raw(r) => (r.name.clone(), None),
        })
        .collect();
    label_paths(path, &labels)
}

/// `tag[name]`, `tag[i]` (1-based, when the tag repeats) or `tag`, joined under `parent`.
pub(crate) fn label_paths(parent: &str, labels: &[(String, Option<String>)]) -> Vec<String> {
    // Per tag: (siblings with the tag, seen so far). Hashed, not scanned: a hostile file
    // can give every sibling its own unknown tag.
    let mut counts: HashMap<&str, (usize, usize)> = HashMap::new();
    for (tag, _) in labels {
        counts.entry(tag.as_str()).or_default().0 += 1;
    }
    labels
        .iter()
        .map(|(tag, name)| {
            let entry = counts.entry(tag.as_str()).or_default();
            entry.1 += 1;
            let (total, index) = *entry;
            let mut out = String::with_capacity(parent.len() + tag.len() + 16);
            if !parent.is_empty() {
                out.push_str(parent);
                out.push('/');
            }
            out.push_str(tag);
            match name {
                Some(n) => {
                    out.push('[');
                    out.push_str(n);
                    out.push(']');
                }
                None if total > 1 => {
                    out.push('[');
                    out.push_str(&index.to_string());
                    out.push(']');
                }
                None => {}
            }
            out
        })
        .collect()
}

fn validate_body(body: &Body, path: &str, names: &mut Names) -> Result<(), MjcfError> {
    let at = || Location::new(&body.span, path);
    check_class(
        body.attrs.childclass.as_ref().map(|a| a.value().as_str()),
        names,
        at,
    )?;
    for (child, p) in body.children.iter().zip(body_child_paths(body, path)) {
        match child {
            BodyChild::Body(b) => {
                if let Some(n) = b.name() {
                    names.claim("body", n, || Location::new(&b.span, &p))?;
                }
                validate_body(b, &p, names)?;
            }
            BodyChild::Geom(g) => {
                if let Some(n) = &g.attrs.name {
                    names.claim("geom", n.value(), || Location::new(&g.span, &p))?;
                }
                check_class(
                    g.attrs.class.as_ref().map(|a| a.value().as_str()),
                    names,
                    || Location::new(&g.span, &p),
                )?;
            }
            BodyChild::Joint(j) => {
                if let Some(n) = &j.attrs.name {
                    names.claim("joint", n.value(), || Location::new(&j.span, &p))?;
                }
                check_class(
                    j.attrs.class.as_ref().map(|a| a.value().as_str()),
                    names,
                    || Location::new(&j.span, &p),
                )?;
            }
            BodyChild::Site(s) => {
                if let Some(n) = &s.attrs.name {
                    names.claim("site", n.value(), || Location::new(&s.span, &p))?;
                }
                check_class(
                    s.attrs.class.as_ref().map(|a| a.value().as_str()),
                    names,
                    || Location::new(&s.span, &p),
                )?;
            }
            BodyChild::Inertial(_)
            | BodyChild::Camera(_)
            | BodyChild::Light(_)
            | BodyChild::Raw(_) => {}
        }
    }
    Ok(())
}

fn section_paths(model: &Mjcf) -> Vec<String> {
    let labels: Vec<(String, Option<String>)> = model
        .sections
        .iter()
        .map(|s| match s {
            Section::Compiler(_) => ("compiler".to_string(), None),
            Section::Option(_) => ("option".to_string(), None),
            Section::Default(d) => (
                "default".to_string(),
                d.attrs.class.as_ref().map(|a| a.value().clone()),
            ),
            Section::Worldbody(_) => ("worldbody".to_string(), None),
            Section::Actuator(_) => ("actuator".to_string(), None),
            Section::Raw(r) => (r.name.clone(), None),
        })
        .collect();
    label_paths("", &labels)
}

/// The structural checks MuJoCo's compiler would make on names and references.
fn validate(model: &Mjcf) -> Result<(), MjcfError> {
    let mut names = Names::default();
    let paths = section_paths(model);
    for (section, path) in model.sections.iter().zip(&paths) {
        if let Section::Default(d) = section {
            collect_classes(d, path, true, &mut names)?;
        }
    }
    names.claim("body", "world", || Location::new(&model.span, ""))?;
    for (section, path) in model.sections.iter().zip(&paths) {
        if let Section::Worldbody(w) = section {
            validate_body(w, path, &mut names)?;
        }
    }
    for (section, path) in model.sections.iter().zip(&paths) {
        let Section::Actuator(a) = section else {
            continue;
        };
        for (child, p) in a.children.iter().zip(actuator_paths(a, path)) {
            let ActuatorChild::Actuator(act) = child else {
                continue;
            };
            let at = || Location::new(&act.span, &p);
            if let Some(n) = &act.attrs.name {
                names.claim("actuator", n.value(), at)?;
            }
            check_class(
                act.attrs.class.as_ref().map(|a| a.value().as_str()),
                &names,
                at,
            )?;
            if let Some(j) = &act.attrs.joint
                && !names.has("joint", j.value())
            {
                return Err(MjcfError::MissingReference {
                    at: at(),
                    kind: "joint",
                    name: j.value().clone(),
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"<mujoco model="m">
  <compiler angle="degree"/>
  <default>
    <joint damping="1"/>
    <default class="stiff"><joint stiffness="5"/></default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="torso" pos="0 0 1">
      <joint name="rootx" type="slide" axis="1 0 0"/>
      <geom type="capsule" size="0.05 0.2"/>
      <geom type="capsule" size="0.05 0.2" pos="0 0 0.1" unknown_attr="kept"/>
      <mystery a="1"><inner/></mystery>
      <body name="leg" pos="0 0 -0.2">
        <joint name="hip" class="stiff" axis="0 -1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.04"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="hip" gear="100"/></actuator>
  <sensor><jointpos joint="hip"/></sensor>
</mujoco>"#;

    fn err(text: &str) -> MjcfError {
        Mjcf::parse_str(text).expect_err("model should be rejected")
    }

    #[test]
    fn parses_and_keeps_unknown_content() {
        let m = Mjcf::parse_str(SMALL).unwrap();
        assert_eq!(m.bodies().len(), 2);
        let text = m.to_mjcf_string();
        assert!(text.contains("unknown_attr=\"kept\""));
        assert!(text.contains("<mystery a=\"1\">"));
        assert!(text.contains("<jointpos joint=\"hip\"/>"));
        let again = Mjcf::parse_str(&text).unwrap();
        assert_eq!(m, again);
        assert_eq!(text, again.to_mjcf_string());
    }

    #[test]
    fn errors_name_line_column_and_path() {
        let bad = SMALL.replace("size=\"0.05 0.2\" pos", "size=\"0.05 0.2 1 2\" pos");
        match err(&bad) {
            MjcfError::InvalidValue { at, attribute, .. } => {
                assert_eq!(attribute, "size");
                assert_eq!(at.path, "worldbody/body[torso]/geom[2]");
                assert_eq!((at.line, at.column), (12, 7));
            }
            other => panic!("unexpected {other}"),
        }
        let bad = SMALL.replace("type=\"slide\"", "type=\"slid\"");
        assert!(matches!(err(&bad), MjcfError::InvalidValue { .. }));
        let bad = SMALL.replace("pos=\"0 0 -0.2\"", "pos=\"0 0 -0.2x\"");
        assert!(matches!(err(&bad), MjcfError::InvalidValue { .. }));
        let bad = SMALL.replace("motor joint=\"hip\"", "motor joint=\"knee\"");
        assert!(matches!(err(&bad), MjcfError::MissingReference { .. }));
        let bad = SMALL.replace("name=\"leg\"", "name=\"torso\"");
        assert!(matches!(
            err(&bad),
            MjcfError::DuplicateName { kind: "body", .. }
        ));
        let bad = SMALL.replace("class=\"stiff\" axis", "class=\"soft\" axis");
        assert!(matches!(err(&bad), MjcfError::UnknownClass { .. }));
        let bad = SMALL.replace("<sensor>", "<sensor");
        assert!(matches!(err(&bad), MjcfError::Xml { .. }));
        let bad = SMALL.replace(
            "<mujoco model=\"m\">",
            "<mujoco model=\"m\"><include file=\"x.xml\"/>",
        );
        assert!(matches!(err(&bad), MjcfError::Include { .. }));
    }

    #[test]
    fn include_is_confined_to_the_model_folder() {
        let dir = std::env::temp_dir().join(format!("graphop-mjcf-include-{}", std::process::id()));
        let sub = dir.join("models");
        std::fs::create_dir_all(&sub).unwrap();
        std::fs::write(
            sub.join("part.xml"),
            "<mujoco><option timestep=\"0.01\"/></mujoco>",
        )
        .unwrap();
        std::fs::write(dir.join("outside.xml"), "<mujoco/>").unwrap();
        let ok = "<mujoco><include file=\"part.xml\"/><worldbody/></mujoco>";
        std::fs::write(sub.join("ok.xml"), ok).unwrap();
        let m = Mjcf::parse_file(&sub.join("ok.xml")).unwrap();
        assert_eq!(
            *m.option().unwrap().attrs.timestep.as_ref().unwrap().value(),
            0.01
        );
        let escape = "<mujoco><include file=\"../outside.xml\"/></mujoco>";
        std::fs::write(sub.join("escape.xml"), escape).unwrap();
        assert!(matches!(
            Mjcf::parse_file(&sub.join("escape.xml")),
            Err(MjcfError::Include { .. })
        ));
        std::fs::write(
            sub.join("cycle.xml"),
            "<mujoco><include file=\"cycle.xml\"/></mujoco>",
        )
        .unwrap();
        assert!(matches!(
            Mjcf::parse_file(&sub.join("cycle.xml")),
            Err(MjcfError::Include { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn label_paths_index_repeated_tags_only() {
        let labels: Vec<(String, Option<String>)> = [
            ("geom", None),
            ("body", Some("a")),
            ("geom", None),
            ("site", None),
            ("body", None),
        ]
        .iter()
        .map(|(t, n)| ((*t).to_string(), n.map(str::to_string)))
        .collect();
        assert_eq!(
            label_paths("p", &labels),
            ["p/geom[1]", "p/body[a]", "p/geom[2]", "p/site", "p/body[2]"]
        );
        assert_eq!(label_paths("", &labels[3..4]), ["site"]);
    }

    /// `n` nested `<tag>`s in the worldbody (or the default section for `default`), one
    /// per line, each holding `inner`, as a hostile user might write them.
    fn nested(tag: &str, n: usize, inner: &str) -> String {
        let mut text = String::from("<mujoco>\n");
        let section = if tag == "default" {
            "default"
        } else {
            "worldbody"
        };
        text.push_str(&format!("<{section}>\n"));
        for i in 0..n {
            let id = if tag == "default" { "class" } else { "name" };
            text.push_str(&format!("<{tag} {id}=\"e{i}\">{inner}\n"));
        }
        for _ in 0..n {
            text.push_str(&format!("</{tag}>"));
        }
        text.push_str(&format!("\n</{section}>\n</mujoco>\n"));
        text
    }

    #[test]
    fn regression_deep_nesting_is_an_error_not_a_stack_overflow() {
        // Before the depth limit, ~3,170 bodies, ~1,360 defaults or ~24,900 unknown
        // elements overflowed the stack while building, resolving or dropping the tree.
        for tag in ["body", "default", "x"] {
            match err(&nested(tag, 30_000, "")) {
                MjcfError::Limit { at, message } => {
                    // <mujoco> and the section take depths 1 and 2: the 98th nested
                    // element, on line 100, is the 100th level.
                    assert_eq!((at.line, at.column), (100, 1), "{tag}");
                    assert!(message.contains(&format!("<{tag}>")), "{message}");
                    assert!(message.contains("100 deep"), "{message}");
                }
                other => panic!("{tag}: unexpected {other}"),
            }
        }
    }

    /// The deepest model MuJoCo 2.2.2 accepts (element depth 99: 96 nested bodies, each
    /// with a joint and a geom, and 96 nested default classes with a joint default) goes through every
    /// recursive pass — parsing, validation, resolution, inertia, edits, writing — on a
    /// thread with a quarter of the main thread's 8 MiB stack.
    #[test]
    fn deepest_accepted_model_passes_every_pass() {
        let run = || {
            let mut text = String::from("<mujoco><default>");
            for i in 0..96 {
                text.push_str(&format!("<default class=\"c{i}\"><joint damping=\"{i}\"/>"));
            }
            text.push_str(&"</default>".repeat(96));
            text.push_str("</default><worldbody>");
            for i in 0..96 {
                text.push_str(&format!(
                    "<body name=\"b{i}\" pos=\"0 0 -0.1\" childclass=\"c{i}\"><joint name=\"j{i}\"/>\
                     <geom type=\"capsule\" size=\"0.01 0.05\"/>"
                ));
            }
            text.push_str(&"</body>".repeat(96));
            text.push_str("</worldbody></mujoco>");
            let model = Mjcf::parse_str(&text).expect("depth 99 is accepted");
            let resolved = model.resolve().expect("resolves");
            assert_eq!(resolved.bodies.len(), 96);
            assert_eq!(resolved.joints[95].damping, 95.0);
            let props = crate::inertia::body_mass_properties(&resolved).expect("masses");
            assert!(props.iter().all(|p| p.mass > 0.0 && p.mass.is_finite()));
            let limbs: Vec<String> = (1..96).map(|i| format!("b{i}")).collect();
            let edits: Vec<crate::Edit> = crate::Quantity::ALL
                .into_iter()
                .filter(|q| *q != crate::Quantity::ActuatorGear)
                .map(|quantity| crate::Edit {
                    quantity,
                    bodies: if quantity == crate::Quantity::TorsoMass {
                        Vec::new()
                    } else {
                        limbs.clone()
                    },
                    factor: 1.5,
                })
                .collect();
            let edited = crate::apply(&model, &edits).expect("edits apply");
            let again = Mjcf::parse_str(&edited.to_mjcf_string()).expect("written model parses");
            assert_eq!(again, edited);
        };
        let thread = std::thread::Builder::new()
            .stack_size(2 << 20)
            .spawn(run)
            .unwrap();
        assert!(thread.join().is_ok(), "a pass failed or overflowed");
        let one_more = nested("body", 98, "");
        assert!(matches!(err(&one_more), MjcfError::Limit { .. }));
        assert!(Mjcf::parse_str(&nested("body", 97, "")).is_ok());
    }

    fn temp_dir(label: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "graphop-mjcf-{label}-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn regression_depth_limit_counts_across_includes() {
        let dir = temp_dir("deep-include");
        // 90 levels in the main file and 20 in the included one: each file alone is
        // within MuJoCo's limit, the expanded model is not.
        let mut main = String::from("<mujoco>\n<worldbody>\n");
        main.push_str(&"<body>\n".repeat(90));
        main.push_str("<include file=\"part.xml\"/>\n");
        main.push_str(&"</body>".repeat(90));
        main.push_str("\n</worldbody>\n</mujoco>\n");
        let part = format!(
            "<mujoco>\n{}{}\n</mujoco>\n",
            "<body>\n".repeat(20),
            "</body>".repeat(20)
        );
        std::fs::write(dir.join("main.xml"), &main).unwrap();
        std::fs::write(dir.join("part.xml"), &part).unwrap();
        match Mjcf::parse_file(&dir.join("main.xml")) {
            Err(MjcfError::Limit { at, .. }) => {
                assert_eq!(
                    at.file.as_deref(),
                    Some(&dir.join("part.xml").canonicalize().unwrap())
                );
                // part.xml line k + 1 holds its k-th body, at depth 92 + k.
                assert_eq!(at.line, 9);
            }
            other => panic!("unexpected {other:?}"),
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Runs `parse` on a model that is (or includes) the FIFO `fifo` and returns its result
    /// without hanging either way: a writer thread waits for a reader, feeds it a valid
    /// model and closes. A reader that refuses the FIFO never opens it, so the test opens it
    /// itself afterwards to release the writer. (Without the refusal the parse succeeds on
    /// the fed model and the caller's assertion fails.)
    fn parse_beside_fifo_writer(
        fifo: &Path,
        parse: impl FnOnce() -> Result<Mjcf, MjcfError>,
    ) -> Result<Mjcf, MjcfError> {
        use std::io::{Read as _, Write as _};
        let status = std::process::Command::new("mkfifo")
            .arg(fifo)
            .status()
            .unwrap();
        assert!(status.success(), "mkfifo {}", fifo.display());
        let path = fifo.to_path_buf();
        let opened = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = std::sync::Arc::clone(&opened);
        let writer = std::thread::spawn(move || {
            let mut w = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
            // Set before writing: a reader sees the end of the data only after this.
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
            let _ = w.write_all(b"<mujoco><worldbody/></mujoco>");
        });
        let result = parse();
        if !opened.load(std::sync::atomic::Ordering::SeqCst) {
            let mut drain = Vec::new();
            std::fs::File::open(fifo)
                .unwrap()
                .read_to_end(&mut drain)
                .unwrap();
        }
        writer.join().unwrap();
        result
    }

    #[test]
    fn regression_fifo_and_directory_are_refused_at_once() {
        let dir = temp_dir("fifo");
        let fifo = dir.join("pipe.xml");
        let top = parse_beside_fifo_writer(&fifo, || Mjcf::parse_file(&fifo));
        assert!(
            matches!(&top, Err(MjcfError::Io { source, .. }) if source.to_string().contains("not a regular file")),
            "{top:?}"
        );
        std::fs::remove_file(&fifo).unwrap();
        let main = dir.join("main.xml");
        std::fs::write(&main, "<mujoco><include file=\"pipe.xml\"/></mujoco>").unwrap();
        let included = parse_beside_fifo_writer(&fifo, || Mjcf::parse_file(&main));
        assert!(
            matches!(included, Err(MjcfError::Io { .. })),
            "{included:?}"
        );
        std::fs::create_dir(dir.join("sub.xml")).unwrap();
        std::fs::write(&main, "<mujoco><include file=\"sub.xml\"/></mujoco>").unwrap();
        assert!(matches!(Mjcf::parse_file(&main), Err(MjcfError::Io { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
