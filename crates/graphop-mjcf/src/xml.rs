//! A plain XML element tree with source positions (the layer under the typed MJCF tree),
//! read with quick-xml and written back deterministically.

use std::cell::Cell;
use std::path::PathBuf;
use std::sync::Arc;

use quick_xml::XmlVersion;
use quick_xml::events::Event;

use crate::error::{Location, MjcfError, Span};

/// One XML element: tag, attributes in source order, text content and children.
#[derive(Debug, Clone, PartialEq)]
pub struct XmlElement {
    /// Tag name.
    pub name: String,
    /// Attributes (name, normalized and unescaped value) in source order.
    pub attrs: Vec<(String, String)>,
    /// Non-whitespace character data directly inside the element (trimmed).
    pub text: String,
    /// Child elements in source order.
    pub children: Vec<XmlElement>,
    /// Position of the start tag.
    pub span: Span,
}

/// Maps byte offsets to 1-based line and column.
///
/// Columns count characters from the start of the line. The reader asks for increasing
/// offsets, so the last answer is kept and the next column is counted from there: the
/// whole document is scanned once, not once per element (a one-line file of 100,000 geoms
/// used to take seconds).
struct LineIndex {
    starts: Vec<usize>,
    /// The last offset answered on a character boundary and its 0-based column.
    cursor: Cell<(usize, usize)>,
    /// Bytes scanned to count columns (a test bounds it by the text length).
    #[cfg(test)]
    scanned: Cell<usize>,
}

impl LineIndex {
    fn new(text: &str) -> Self {
        let mut starts = vec![0];
        starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        Self {
            starts,
            cursor: Cell::new((0, 0)),
            #[cfg(test)]
            scanned: Cell::new(0),
        }
    }

    fn position(&self, text: &str, offset: usize) -> (u32, u32) {
        let offset = offset.min(text.len());
        let line = self
            .starts
            .partition_point(|&s| s <= offset)
            .saturating_sub(1);
        let start = self.starts[line];
        let (last, last_column) = self.cursor.get();
        let (from, base) = if (start..=offset).contains(&last) {
            (last, last_column)
        } else {
            (start, 0)
        };
        #[cfg(test)]
        self.scanned.set(self.scanned.get() + (offset - from));
        let column = match text.get(from..offset) {
            Some(s) => {
                let column = base + s.chars().count();
                self.cursor.set((offset, column));
                column
            }
            // Not a character boundary: the byte distance, as before.
            None => text
                .get(start..offset)
                .map_or(offset - start, |s| s.chars().count()),
        };
        (
            u32::try_from(line + 1).unwrap_or(u32::MAX),
            u32::try_from(column + 1).unwrap_or(u32::MAX),
        )
    }
}

/// Deepest element nesting accepted, the root element counting as depth 1: MuJoCo 2.2.2
/// reads MJCF with tinyxml2 9.0.0, whose `TINYXML2_MAX_ELEMENT_DEPTH` (100, counting the
/// document itself) refuses a 100th nested element with `XML_ELEMENT_DEPTH_EXCEEDED`.
/// Every recursive pass over the tree is bounded by it.
pub const MAX_ELEMENT_DEPTH: usize = 99;

/// Most elements accepted in one model (all its includes together). MuJoCo has no such
/// limit; this one bounds memory (about 1.7 kB per element through the whole graph
/// pipeline, so under 1 GB) while leaving room for 100,000 geoms in one body.
pub const MAX_ELEMENTS: usize = 500_000;

/// How much of the reader's limits a document may use: the depth of the element it is
/// expanded into (0 for a model's own file) and the elements still allowed.
#[derive(Debug)]
pub struct Budget {
    /// Depth already taken by the enclosing elements (an include's position).
    pub base_depth: usize,
    /// Elements still allowed before [`MAX_ELEMENTS`] is reached.
    pub elements_left: usize,
}

impl Default for Budget {
    fn default() -> Self {
        Self {
            base_depth: 0,
            elements_left: MAX_ELEMENTS,
        }
    }
}

impl Budget {
    /// Takes one element at nesting `depth` (within its document) from the budget; an error
    /// names the element when it is too deep or one too many.
    fn take(&mut self, depth: usize, element: &XmlElement) -> Result<(), MjcfError> {
        let limit = |message: String| MjcfError::Limit {
            at: Location::new(&element.span, ""),
            message,
        };
        let depth = self.base_depth + depth;
        if depth > MAX_ELEMENT_DEPTH {
            return Err(limit(format!(
                "element <{}> is nested {depth} deep; MuJoCo accepts at most \
                 {MAX_ELEMENT_DEPTH} levels (tinyxml2 XML_ELEMENT_DEPTH_EXCEEDED)",
                element.name
            )));
        }
        self.elements_left = self.elements_left.checked_sub(1).ok_or_else(|| {
            limit(format!(
                "element <{}> is past the limit of {MAX_ELEMENTS} elements per model",
                element.name
            ))
        })?;
        Ok(())
    }
}

/// Parses `text` into its single root element.
///
/// `file` only labels positions in errors and spans. Nesting deeper than
/// [`MAX_ELEMENT_DEPTH`] or more than [`MAX_ELEMENTS`] elements are errors naming the
/// element and its line, found before any recursion. (The crate parses through
/// [`parse_xml_within`]; this is its tests' entry.)
#[cfg(test)]
pub fn parse_xml(text: &str, file: Option<PathBuf>) -> Result<XmlElement, MjcfError> {
    parse_xml_within(text, file, &mut Budget::default())
}

/// Parses `text` into its single root element, for a document placed at
/// `budget.base_depth` inside another, sharing its element budget (which it decrements).
///
/// `file` only labels positions in errors and spans. Nesting deeper than
/// [`MAX_ELEMENT_DEPTH`] or more than [`MAX_ELEMENTS`] elements are errors naming the
/// element and its line, found before any recursion.
pub fn parse_xml_within(
    text: &str,
    file: Option<PathBuf>,
    budget: &mut Budget,
) -> Result<XmlElement, MjcfError> {
    let file = file.map(Arc::new);
    let index = LineIndex::new(text);
    let span_at = |offset: u64| {
        let (line, column) = index.position(text, usize::try_from(offset).unwrap_or(usize::MAX));
        Span {
            file: file.clone(),
            line,
            column,
        }
    };
    let xml_error = |offset: u64, message: String| MjcfError::Xml {
        at: Location::new(&span_at(offset), ""),
        message,
    };
    let mut reader = quick_xml::Reader::from_str(text);
    reader.config_mut().check_end_names = true;
    let mut stack: Vec<XmlElement> = Vec::new();
    let mut root: Option<XmlElement> = None;
    loop {
        let before = reader.buffer_position();
        let event = reader
            .read_event()
            .map_err(|e| xml_error(reader.error_position(), e.to_string()))?;
        match event {
            Event::Start(start) => {
                let element =
                    element_from_tag(&start, span_at(before)).map_err(|m| xml_error(before, m))?;
                budget.take(stack.len() + 1, &element)?;
                stack.push(element);
            }
            Event::Empty(start) => {
                let element =
                    element_from_tag(&start, span_at(before)).map_err(|m| xml_error(before, m))?;
                budget.take(stack.len() + 1, &element)?;
                attach(&mut stack, &mut root, element).map_err(|m| xml_error(before, m))?;
            }
            Event::End(_) => {
                let element = stack
                    .pop()
                    .ok_or_else(|| xml_error(before, "unexpected end tag".to_string()))?;
                attach(&mut stack, &mut root, element).map_err(|m| xml_error(before, m))?;
            }
            Event::Text(t) => {
                let content = t.xml10_content();
                push_text(&mut stack, &content).map_err(|m| xml_error(before, m))?;
            }
            Event::CData(c) => {
                let content = c.xml10_content().into_owned();
                push_text(&mut stack, &content).map_err(|m| xml_error(before, m))?;
            }
            Event::GeneralRef(r) => {
                let entity = format!("&{};", &*r);
                let resolved = quick_xml::escape::unescape(&entity)
                    .map_err(|e| xml_error(before, format!("in text: {e}")))?
                    .into_owned();
                push_text(&mut stack, &resolved).map_err(|m| xml_error(before, m))?;
            }
            Event::Comment(_) | Event::Decl(_) | Event::PI(_) | Event::DocType(_) => {}
            Event::Eof => break,
        }
    }
    if let Some(open) = stack.last() {
        return Err(xml_error(
            u64::try_from(text.len()).unwrap_or(u64::MAX),
            format!("element <{}> is never closed", open.name),
        ));
    }
    root.ok_or_else(|| xml_error(0, "document has no root element".to_string()))
}

fn element_from_tag(
    start: &quick_xml::events::BytesStart<'_>,
    span: Span,
) -> Result<XmlElement, String> {
    let name = start.name().as_ref().to_string();
    if !is_xml_name(&name) {
        return Err(format!("invalid element name `{name}`"));
    }
    let mut attrs = Vec::new();
    for attr in start.attributes() {
        let attr = attr.map_err(|e| format!("in <{name}>: {e}"))?;
        let key = attr.key.as_ref().to_string();
        if !is_xml_name(&key) {
            return Err(format!("invalid attribute name `{key}` in <{name}>"));
        }
        let value = attr
            .normalized_value(XmlVersion::Implicit1_0)
            .map_err(|e| format!("in <{name} {key}>: {e}"))?
            .into_owned();
        attrs.push((key, value));
    }
    Ok(XmlElement {
        name,
        attrs,
        text: String::new(),
        children: Vec::new(),
        span,
    })
}

fn attach(
    stack: &mut [XmlElement],
    root: &mut Option<XmlElement>,
    mut element: XmlElement,
) -> Result<(), String> {
    let trimmed = element.text.trim();
    if trimmed.len() != element.text.len() {
        element.text = trimmed.to_string();
    }
    match stack.last_mut() {
        Some(parent) => {
            parent.children.push(element);
            Ok(())
        }
        None if root.is_none() => {
            *root = Some(element);
            Ok(())
        }
        None => Err(format!("second root element <{}>", element.name)),
    }
}

/// Appends character data to the open element; text is trimmed when the element closes.
fn push_text(stack: &mut [XmlElement], text: &str) -> Result<(), String> {
    match stack.last_mut() {
        Some(parent) => {
            parent.text.push_str(text);
            Ok(())
        }
        None if text.trim().is_empty() => Ok(()),
        None => Err(format!("text outside the root element: `{}`", text.trim())),
    }
}

/// Whether `name` is an XML name (ASCII subset: letter, `_` or `:` first, then letters,
/// digits, `_`, `:`, `.`, `-`; any non-ASCII character is accepted).
fn is_xml_name(name: &str) -> bool {
    let mut chars = name.chars();
    let first_ok = chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_' || c == ':' || !c.is_ascii());
    first_ok
        && chars.all(|c| {
            c.is_ascii_alphanumeric() || matches!(c, '_' | ':' | '.' | '-') || !c.is_ascii()
        })
}

/// Escapes an attribute value so that reading it back yields exactly `value`
/// (tabs and newlines become character references, which attribute normalization keeps).
fn escape_attr(value: &str, out: &mut String) {
    for ch in value.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\n' => out.push_str("&#10;"),
            '\r' => out.push_str("&#13;"),
            '\t' => out.push_str("&#9;"),
            c => out.push(c),
        }
    }
}

fn escape_text(value: &str, out: &mut String) {
    for ch in value.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '\r' => out.push_str("&#13;"),
            c => out.push(c),
        }
    }
}

/// Writes `element` as indented XML (two spaces per level, one element per line, a final
/// newline). Deterministic: the output depends only on the element tree.
pub fn write_xml(element: &XmlElement) -> String {
    let mut out = String::new();
    write_element(element, 0, &mut out);
    out
}

fn write_element(element: &XmlElement, depth: usize, out: &mut String) {
    for _ in 0..depth {
        out.push_str("  ");
    }
    out.push('<');
    out.push_str(&element.name);
    for (k, v) in &element.attrs {
        out.push(' ');
        out.push_str(k);
        out.push_str("=\"");
        escape_attr(v, out);
        out.push('"');
    }
    if element.children.is_empty() && element.text.is_empty() {
        out.push_str("/>\n");
        return;
    }
    out.push('>');
    if element.children.is_empty() {
        escape_text(&element.text, out);
    } else {
        out.push('\n');
        if !element.text.is_empty() {
            for _ in 0..=depth {
                out.push_str("  ");
            }
            escape_text(&element.text, out);
            out.push('\n');
        }
        for child in &element.children {
            write_element(child, depth + 1, out);
        }
        for _ in 0..depth {
            out.push_str("  ");
        }
    }
    out.push_str("</");
    out.push_str(&element.name);
    out.push_str(">\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_are_one_based_lines_and_columns() {
        let root = parse_xml("<a>\n  <b x=\"1\"/>\n</a>", None).unwrap();
        assert_eq!((root.span.line, root.span.column), (1, 1));
        let b = &root.children[0];
        assert_eq!((b.span.line, b.span.column), (2, 3));
        assert_eq!(b.attrs, vec![("x".to_string(), "1".to_string())]);
    }

    #[test]
    fn malformed_xml_is_an_error_with_position() {
        let err = parse_xml("<a>\n<b></c>\n</a>", None).unwrap_err();
        match err {
            MjcfError::Xml { at, .. } => assert_eq!(at.line, 2),
            other => panic!("unexpected error {other}"),
        }
        assert!(parse_xml("<a><b></a>", None).is_err());
        assert!(parse_xml("<a/><b/>", None).is_err());
        assert!(parse_xml("", None).is_err());
        assert!(parse_xml("<a x=\"1\" x=\"2\"/>", None).is_err());
    }

    #[test]
    fn regression_text_around_entities_keeps_its_spacing() {
        let root = parse_xml("<a>x/&gt;y <b/> z</a>", None).unwrap();
        assert_eq!(root.text, "x/>y  z");
        assert_eq!(parse_xml(&write_xml(&root), None).unwrap(), root);
    }

    #[test]
    fn regression_invalid_names_are_rejected() {
        assert!(parse_xml("<a><<geom/></a>", None).is_err());
        assert!(parse_xml("<a 1x=\"2\"/>", None).is_err());
        assert!(parse_xml("<a><b-c d.e=\"1\"/></a>", None).is_ok());
    }

    #[test]
    fn write_then_parse_is_identity() {
        let text = "<r a=\"x&amp;y &lt;&quot;\" b=\"1\"><c>t &amp; u</c><d/></r>";
        let root = parse_xml(text, None).unwrap();
        let written = write_xml(&root);
        let again = parse_xml(&written, None).unwrap();
        assert_eq!(root, again);
        assert_eq!(written, write_xml(&again));
    }

    /// The old index counted each column from the start of its line: quadratic in a
    /// one-line file (100,000 geoms on one line took 5–8 s in `cargo xtask graph`).
    #[test]
    fn regression_columns_of_a_one_line_file_are_counted_once() {
        let text = format!("<a>{}</a>", "<g é=\"1\"/>".repeat(10_000));
        let index = LineIndex::new(&text);
        let offsets: Vec<usize> = text.match_indices('<').map(|(i, _)| i).collect();
        for (k, &offset) in offsets.iter().enumerate() {
            if k % 97 != 0 {
                index.position(&text, offset);
                continue;
            }
            let naive = text[..offset].chars().count() + 1;
            assert_eq!(index.position(&text, offset), (1, naive as u32));
        }
        assert!(index.scanned.get() <= text.len(), "{}", index.scanned.get());
        // An earlier offset (an error position) is still answered exactly.
        assert_eq!(index.position(&text, 3), (1, 4));
        let root = parse_xml(&text, None).unwrap();
        assert_eq!(
            root.children[9_999].span.column,
            offsets[10_000] as u32 - 9_999 + 1
        );
    }

    #[test]
    fn element_count_is_bounded() {
        // The root and MAX_ELEMENTS - 1 children fit; one more is refused where it starts.
        let fits = format!("<r>{}</r>", "<a/>".repeat(MAX_ELEMENTS - 1));
        assert!(parse_xml(&fits, None).is_ok());
        let over = format!("<r>{}\n<b/></r>", "<a/>".repeat(MAX_ELEMENTS - 1));
        match parse_xml(&over, None) {
            Err(MjcfError::Limit { at, message }) => {
                assert_eq!((at.line, at.column), (2, 1));
                assert!(message.contains("<b>"), "{message}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }
}
