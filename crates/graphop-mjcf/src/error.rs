//! Typed errors of the MJCF layer, each naming the file, line, column and element path.

use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;

/// Where an element came from: file (if the model was read from disk), 1-based line and
/// column of its start tag.
///
/// A span is bookkeeping, not part of the tree: two spans always compare equal, so a tree
/// parsed from written text equals the tree it was written from.
#[derive(Debug, Clone, Default)]
pub struct Span {
    /// Source file, `None` for a model parsed from a string.
    pub file: Option<Arc<PathBuf>>,
    /// 1-based line of the start tag.
    pub line: u32,
    /// 1-based column (in characters) of the start tag's `<`.
    pub column: u32,
}

impl PartialEq for Span {
    fn eq(&self, _other: &Self) -> bool {
        true
    }
}

/// A position in the model: file, line, column and the element path, e.g.
/// `worldbody/body[torso]/geom[2]` (a named element shows its name, an unnamed one its
/// 1-based index among the siblings with the same tag).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// Source file, `None` for a model parsed from a string.
    pub file: Option<Arc<PathBuf>>,
    /// 1-based line.
    pub line: u32,
    /// 1-based column.
    pub column: u32,
    /// Element path below the `<mujoco>` root.
    pub path: String,
}

impl Location {
    /// The location of an element with the given span and path.
    pub fn new(span: &Span, path: &str) -> Self {
        Self {
            file: span.file.clone(),
            line: span.line,
            column: span.column,
            path: path.to_string(),
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.file {
            Some(p) => write!(f, "{}:{}:{}", p.display(), self.line, self.column)?,
            None => write!(f, "<string>:{}:{}", self.line, self.column)?,
        }
        if !self.path.is_empty() {
            write!(f, " ({})", self.path)?;
        }
        Ok(())
    }
}

/// Everything that can be wrong with an MJCF model as this crate reads it.
#[derive(Debug, thiserror::Error)]
pub enum MjcfError {
    /// The model file (or an included file) could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file that could not be read.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The text is not well-formed XML.
    #[error("{at}: malformed XML: {message}")]
    Xml {
        /// Where the parser stopped.
        at: Location,
        /// What the XML parser reported.
        message: String,
    },
    /// An attribute value does not parse as its type (number, arity, keyword).
    #[error("{at}: attribute `{attribute}` = \"{value}\": expected {expected}")]
    InvalidValue {
        /// The element carrying the attribute.
        at: Location,
        /// Attribute name.
        attribute: String,
        /// The offending text.
        value: String,
        /// What was expected instead.
        expected: String,
    },
    /// An element in a place MuJoCo does not accept it, or a structural rule broken.
    #[error("{at}: {message}")]
    Structure {
        /// The offending element.
        at: Location,
        /// What is wrong.
        message: String,
    },
    /// Two objects of the same kind share a name.
    #[error("{at}: duplicate {kind} name `{name}`")]
    DuplicateName {
        /// The second element with the name.
        at: Location,
        /// Object kind (`body`, `joint`, `geom`, `site`, `actuator`, `default class`).
        kind: &'static str,
        /// The repeated name.
        name: String,
    },
    /// A `class` or `childclass` names no default class.
    #[error("{at}: unknown default class `{class}`")]
    UnknownClass {
        /// The element naming the class.
        at: Location,
        /// The missing class.
        class: String,
    },
    /// A reference to a missing object, e.g. an actuator naming a missing joint.
    #[error("{at}: {kind} `{name}` does not exist")]
    MissingReference {
        /// The referring element.
        at: Location,
        /// Kind of the referenced object.
        kind: &'static str,
        /// The missing name.
        name: String,
    },
    /// An `include` that cannot be honoured: it leaves the model's folder, forms a cycle,
    /// or the model has no folder (parsed from a string).
    #[error("{at}: include `{file}` refused: {reason}")]
    Include {
        /// The include element.
        at: Location,
        /// The `file` attribute.
        file: String,
        /// Why it was refused.
        reason: String,
    },
    /// A limit of the reader: elements nested deeper than MuJoCo accepts, or too many
    /// elements in one model.
    #[error("{at}: {message}")]
    Limit {
        /// The element past the limit.
        at: Location,
        /// Which limit, and by how much.
        message: String,
    },
    /// A computed physical quantity (mass, inertia, center of mass) that is not finite, or
    /// negative where physics requires it to be positive; `field` names the attribute that
    /// led to it.
    #[error("{at}: `{field}`: {message}")]
    Unphysical {
        /// The geom or body concerned.
        at: Location,
        /// The attribute that caused it (`size`, `mass`, `density`, `pos`, …).
        field: String,
        /// What is wrong, with the computed value.
        message: String,
    },
    /// Valid MJCF that this crate does not handle (e.g. global coordinates, mesh inertia).
    #[error("{at}: unsupported: {message}")]
    Unsupported {
        /// The element concerned.
        at: Location,
        /// What is not supported.
        message: String,
    },
    // Edits (`edit::apply`): each names the quantity being edited.
    /// The factor is not finite or not positive.
    #[error("{quantity}: factor {factor} must be finite and > 0")]
    InvalidFactor {
        /// The edit's quantity.
        quantity: &'static str,
        /// The offending factor.
        factor: f64,
    },
    /// No body with that name.
    #[error("{quantity}: unknown body `{name}`")]
    UnknownBody {
        /// The edit's quantity.
        quantity: &'static str,
        /// The missing name.
        name: String,
    },
    /// A body named twice in one edit.
    #[error("{quantity}: body `{name}` named twice")]
    DuplicateBody {
        /// The edit's quantity.
        quantity: &'static str,
        /// The repeated name.
        name: String,
    },
    /// The edit names no body.
    #[error("{quantity}: no bodies given")]
    NoBodies {
        /// The edit's quantity.
        quantity: &'static str,
    },
    /// The body's role does not fit the quantity (root joints are never edited; torso
    /// mass applies to root bodies only).
    #[error("{quantity}: body `{body}` {reason}")]
    WrongBody {
        /// The edit's quantity.
        quantity: &'static str,
        /// The body.
        body: String,
        /// Why it does not fit.
        reason: &'static str,
    },
    /// The body has nothing this quantity scales (no geom, no limb joint, no actuator).
    #[error("{quantity}: body `{body}` has no {what}")]
    NothingToEdit {
        /// The edit's quantity.
        quantity: &'static str,
        /// The body.
        body: String,
        /// What is missing.
        what: &'static str,
    },
    /// An edit gave a value that is not finite (a factor too large for the quantity).
    #[error("{quantity}: {path}: edited `{field}` is not finite")]
    EditedNonFinite {
        /// The edit's quantity.
        quantity: &'static str,
        /// Element path of the joint, actuator or body.
        path: String,
        /// The edited attribute.
        field: &'static str,
    },
    /// A geom whose length this crate cannot scale.
    #[error("{quantity}: {path}: cannot scale the length of a {kind} geom")]
    UnsupportedGeom {
        /// The edit's quantity.
        quantity: &'static str,
        /// Element path of the geom.
        path: String,
        /// Geom type keyword.
        kind: &'static str,
    },
}
