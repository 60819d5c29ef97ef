//! Attribute values: a typed value together with the exact text it was read from.
//!
//! A number that is never edited is written back with its original text; an edited one is
//! formatted with Rust's shortest round-trip formatting (`{}`), so `0.19999999999999996`
//! survives any number of parse/write cycles.

/// A value type that an MJCF attribute can hold.
pub trait AttrValue: Clone + PartialEq + Sized {
    /// Parses attribute text; `Err` carries what was expected (for the error message).
    fn parse_text(text: &str) -> Result<Self, String>;
    /// Formats the value as attribute text (shortest round-trip for numbers).
    fn to_text(&self) -> String;
    /// MuJoCo default inheritance of this value over `base`: by default the own value wins
    /// entirely; real vectors of variable length overwrite only their leading entries.
    fn inherit(&self, _base: &Self) -> Self {
        self.clone()
    }
}

/// An attribute: its value and the text it is written as.
#[derive(Debug, Clone, PartialEq)]
pub struct Attr<T> {
    value: T,
    text: String,
}

impl<T: AttrValue> Attr<T> {
    /// A new attribute holding `value`, formatted canonically.
    pub fn new(value: T) -> Self {
        let text = value.to_text();
        Self { value, text }
    }

    /// Parses attribute text, keeping the text verbatim.
    pub fn parse(text: &str) -> Result<Self, String> {
        Ok(Self {
            value: T::parse_text(text)?,
            text: text.to_string(),
        })
    }

    /// The typed value.
    pub fn value(&self) -> &T {
        &self.value
    }

    /// The text written back (the source text unless the value was edited).
    pub fn text(&self) -> &str {
        &self.text
    }

    /// Inheritance of this attribute over a default's attribute (see [`AttrValue::inherit`]).
    pub fn inherit(&self, base: &Self) -> Self {
        let value = self.value.inherit(&base.value);
        if value == self.value {
            self.clone()
        } else {
            Self::new(value)
        }
    }
}

/// Replaces `slot` with `value` unless it already holds exactly that value, so that an
/// unchanged number keeps its source text (multiplier 1 leaves the text byte-identical).
pub fn set_attr<T: AttrValue>(slot: &mut Option<Attr<T>>, value: T) {
    if slot.as_ref().is_some_and(|a| *a.value() == value) {
        return;
    }
    *slot = Some(Attr::new(value));
}

fn parse_real(token: &str) -> Result<f64, String> {
    match token.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("a finite real number, got `{token}`")),
    }
}

impl AttrValue for f64 {
    fn parse_text(text: &str) -> Result<Self, String> {
        let mut tokens = text.split_ascii_whitespace();
        match (tokens.next(), tokens.next()) {
            (Some(t), None) => parse_real(t),
            _ => Err("one real number".to_string()),
        }
    }
    fn to_text(&self) -> String {
        format!("{self}")
    }
}

impl AttrValue for i32 {
    fn parse_text(text: &str) -> Result<Self, String> {
        text.trim()
            .parse::<i32>()
            .map_err(|_| "an integer".to_string())
    }
    fn to_text(&self) -> String {
        format!("{self}")
    }
}

impl AttrValue for String {
    fn parse_text(text: &str) -> Result<Self, String> {
        Ok(text.to_string())
    }
    fn to_text(&self) -> String {
        self.clone()
    }
}

fn join_reals(values: &[f64]) -> String {
    let mut out = String::new();
    for (i, v) in values.iter().enumerate() {
        if i > 0 {
            out.push(' ');
        }
        out.push_str(&format!("{v}"));
    }
    out
}

impl<const N: usize> AttrValue for [f64; N] {
    fn parse_text(text: &str) -> Result<Self, String> {
        let mut out = [0.0; N];
        let mut count = 0;
        for token in text.split_ascii_whitespace() {
            if count == N {
                return Err(format!("exactly {N} real numbers"));
            }
            out[count] = parse_real(token)?;
            count += 1;
        }
        if count != N {
            return Err(format!("exactly {N} real numbers"));
        }
        Ok(out)
    }
    fn to_text(&self) -> String {
        join_reals(self)
    }
}

/// A real vector with 1 to `MAX` entries (MuJoCo fills the rest from the defaults), e.g.
/// geom `size` (≤ 3), `friction` (≤ 3), actuator `gear` (≤ 6).
#[derive(Debug, Clone, PartialEq)]
pub struct Reals<const MAX: usize>(Vec<f64>);

impl<const MAX: usize> Reals<MAX> {
    /// A vector of 1..=MAX entries; `None` for an empty or too long one.
    pub fn new(values: Vec<f64>) -> Option<Self> {
        (!values.is_empty() && values.len() <= MAX).then_some(Self(values))
    }

    /// The given entries.
    pub fn as_slice(&self) -> &[f64] {
        &self.0
    }

    /// `base` with its leading entries replaced by these (MuJoCo's partial read).
    pub fn overlay(&self, base: [f64; MAX]) -> [f64; MAX] {
        let mut out = base;
        out[..self.0.len()].copy_from_slice(&self.0);
        out
    }
}

impl<const MAX: usize> AttrValue for Reals<MAX> {
    fn parse_text(text: &str) -> Result<Self, String> {
        let values = text
            .split_ascii_whitespace()
            .map(parse_real)
            .collect::<Result<Vec<_>, _>>()?;
        Self::new(values).ok_or_else(|| format!("1 to {MAX} real numbers"))
    }
    fn to_text(&self) -> String {
        join_reals(&self.0)
    }
    fn inherit(&self, base: &Self) -> Self {
        if base.0.len() <= self.0.len() {
            return self.clone();
        }
        let mut values = base.0.clone();
        values[..self.0.len()].copy_from_slice(&self.0);
        Self(values)
    }
}

/// Declares a keyword enum with its MJCF spellings.
macro_rules! keyword_enum {
    ($(#[$meta:meta])* pub enum $name:ident { $($(#[$vmeta:meta])* $variant:ident = $text:literal),* $(,)? }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vmeta])* $variant),*
        }
        impl $name {
            /// The MJCF keyword.
            pub fn keyword(self) -> &'static str {
                match self { $(Self::$variant => $text),* }
            }
        }
        impl AttrValue for $name {
            fn parse_text(text: &str) -> Result<Self, String> {
                match text.trim() {
                    $($text => Ok(Self::$variant),)*
                    _ => Err(format!("one of {}", [$(concat!("`", $text, "`")),*].join(", "))),
                }
            }
            fn to_text(&self) -> String {
                self.keyword().to_string()
            }
        }
    };
}

keyword_enum! {
    /// Geom shape (`geom@type`).
    pub enum GeomType {
        /// Infinite plane.
        Plane = "plane",
        /// Height field.
        Hfield = "hfield",
        /// Sphere, size = (radius).
        Sphere = "sphere",
        /// Capsule, size = (radius, half-length).
        Capsule = "capsule",
        /// Ellipsoid, size = three semi-axes.
        Ellipsoid = "ellipsoid",
        /// Cylinder, size = (radius, half-length).
        Cylinder = "cylinder",
        /// Box, size = three half-sizes.
        Box = "box",
        /// Mesh.
        Mesh = "mesh",
        /// Signed distance field (newer MuJoCo).
        Sdf = "sdf",
    }
}

keyword_enum! {
    /// Joint kind (`joint@type`).
    pub enum JointType {
        /// Free joint (6 DOF).
        Free = "free",
        /// Ball joint (3 rotational DOF).
        Ball = "ball",
        /// Prismatic joint.
        Slide = "slide",
        /// Revolute joint.
        Hinge = "hinge",
    }
}

keyword_enum! {
    /// Angle unit of the model (`compiler@angle`).
    pub enum Angle {
        /// Degrees (MuJoCo's default).
        Degree = "degree",
        /// Radians.
        Radian = "radian",
    }
}

keyword_enum! {
    /// Frame convention (`compiler@coordinate`).
    pub enum Coordinate {
        /// Positions and orientations relative to the parent body (the default).
        Local = "local",
        /// Global coordinates (MuJoCo 2.2 only, unsupported here).
        Global = "global",
    }
}

keyword_enum! {
    /// A MuJoCo three-valued flag (`true`, `false`, `auto`).
    pub enum TriBool {
        /// Yes.
        True = "true",
        /// No.
        False = "false",
        /// Decided by the compiler.
        Auto = "auto",
    }
}

keyword_enum! {
    /// The actuator element kinds read as typed actuators.
    pub enum ActuatorKind {
        /// `<motor>`: force = gear × control.
        Motor = "motor",
        /// `<position>` servo.
        Position = "position",
        /// `<velocity>` servo.
        Velocity = "velocity",
        /// `<general>` actuator.
        General = "general",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_keep_source_text_and_format_shortest() {
        let a = Attr::<f64>::parse(" .2000 ").unwrap();
        assert_eq!(*a.value(), 0.2);
        assert_eq!(a.text(), " .2000 ");
        assert_eq!(
            Attr::new(0.19999999999999996_f64).text(),
            "0.19999999999999996"
        );
        assert_eq!(Attr::new(1e-8_f64).text().parse::<f64>().unwrap(), 1e-8);
    }

    #[test]
    fn arity_and_finiteness_are_checked() {
        assert!(<[f64; 3]>::parse_text("1 2").is_err());
        assert!(<[f64; 3]>::parse_text("1 2 3 4").is_err());
        assert!(<[f64; 3]>::parse_text("1 2 x").is_err());
        assert!(<f64>::parse_text("nan").is_err());
        assert!(<f64>::parse_text("1 2").is_err());
        assert!(Reals::<3>::parse_text("1 2 3 4").is_err());
        assert!(Reals::<3>::parse_text("").is_err());
        assert_eq!(
            Reals::<3>::parse_text("1 2").unwrap().as_slice(),
            &[1.0, 2.0]
        );
        assert!(GeomType::parse_text("capsul").is_err());
    }

    #[test]
    fn partial_vectors_inherit_the_tail() {
        let own = Reals::<3>::parse_text("0.9").unwrap();
        let base = Reals::<3>::parse_text("0.7 0.1 0.1").unwrap();
        assert_eq!(own.inherit(&base).as_slice(), &[0.9, 0.1, 0.1]);
        assert_eq!(own.overlay([1.0, 0.005, 0.0001]), [0.9, 0.005, 0.0001]);
    }

    #[test]
    fn set_attr_keeps_text_of_equal_value() {
        let mut slot = Some(Attr::<f64>::parse("0.20").unwrap());
        set_attr(&mut slot, 0.2);
        assert_eq!(slot.as_ref().unwrap().text(), "0.20");
        set_attr(&mut slot, 0.3);
        assert_eq!(slot.as_ref().unwrap().text(), "0.3");
    }
}
