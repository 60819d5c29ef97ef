//! Reading MJCF: XML, `include` expansion confined to the model's folder, the typed tree,
//! and the structural checks (unique names, known classes, actuator targets).

use std::collections::{HashMap, HashSet};
use std::path::{Component, Path, PathBuf};

use crate::error::{Location, MjcfError};
use crate::tree::{
    ActuatorChild, Body, BodyChild, DefaultChild, DefaultClass, Mjcf, Section, child_paths,
    mjcf_from_xml, mjcf_to_xml,
};
use crate::xml::{XmlElement, parse_xml, write_xml};

/// Deepest include nesting accepted.
const MAX_INCLUDE_DEPTH: usize = 16;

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
        let text = std::fs::read_to_string(path).map_err(|source| MjcfError::Io {
            path: path.to_path_buf(),
            source,
        })?;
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
        let mut root = parse_xml(text, file.map(Path::to_path_buf))?;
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
            expand_includes(&mut root, "", folder.as_deref(), &mut stack)?;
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

fn expand_includes(
    element: &mut XmlElement,
    path: &str,
    folder: Option<&Path>,
    stack: &mut Vec<PathBuf>,
) -> Result<(), MjcfError> {
    if !has_include(element) {
        return Ok(());
    }
    let paths = child_paths(path, &element.children);
    let children = std::mem::take(&mut element.children);
    for (mut child, child_path) in children.into_iter().zip(paths) {
        if child.name != "include" {
            expand_includes(&mut child, &child_path, folder, stack)?;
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
        let Some(folder) = folder else {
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
        if stack.contains(&target) {
            return Err(refuse("include cycle"));
        }
        if stack.len() >= MAX_INCLUDE_DEPTH {
            return Err(refuse("includes nested too deeply"));
        }
        let text = std::fs::read_to_string(&target).map_err(|source| MjcfError::Io {
            path: target.clone(),
            source,
        })?;
        let mut included = parse_xml(&text, Some(target.clone()))?;
        if included.name != "mujoco" {
            return Err(MjcfError::Structure {
                at: Location::new(&included.span, ""),
                message: format!("included root is <{}>, expected <mujoco>", included.name),
            });
        }
        stack.push(target);
        expand_includes(&mut included, &child_path, Some(folder), stack)?;
        stack.pop();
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

/// `tag[name]`, `tag[i]` (1-based, when the tag repeats) or `tag`, joined under `parent`.
pub(crate) fn label_paths(parent: &str, labels: &[(String, Option<String>)]) -> Vec<String> {
    // Few distinct tags per element: linear scans beat hashing here.
    let mut counts: Vec<(&str, usize, usize)> = Vec::new();
    for (tag, _) in labels {
        match counts.iter_mut().find(|(t, _, _)| *t == tag.as_str()) {
            Some(entry) => entry.1 += 1,
            None => counts.push((tag.as_str(), 1, 0)),
        }
    }
    labels
        .iter()
        .map(|(tag, name)| {
            let Some(entry) = counts.iter_mut().find(|(t, _, _)| *t == tag.as_str()) else {
                unreachable!("every tag was counted above")
            };
            entry.2 += 1;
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
                None if entry.1 > 1 => {
                    out.push('[');
                    out.push_str(&entry.2.to_string());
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
        let labels: Vec<(String, Option<String>)> = a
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
        for (child, p) in a.children.iter().zip(label_paths(path, &labels)) {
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
}
