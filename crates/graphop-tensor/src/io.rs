//! safetensors checkpoints: f32 2-D tensors plus a string metadata map, written
//! atomically (temporary file in the same directory, then rename), read back with checks
//! of names, shapes and dtypes. Every file carries a SHA-256 of its metadata and tensors
//! (metadata key [`CHECKSUM_KEY`]) that loading verifies: a flipped bit is an error naming
//! the file, never a silently different model.

use crate::error::{Result, TensorError};
use crate::param::ParamStore;
use crate::tensor::Tensor;
use safetensors::{Dtype, SafeTensorError, SafeTensors, View};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::Path;

/// Metadata key that records which kind of file this is.
pub const FORMAT_KEY: &str = "graphop.format";

/// Metadata key of the file's content hash: SHA-256 over the other metadata entries (in key
/// order) and every tensor (in name order: name, shape, little-endian values).
pub const CHECKSUM_KEY: &str = "graphop.checksum";

/// The content hash of a checkpoint's metadata (without the checksum) and tensors.
fn checksum<'a>(
    metadata: &BTreeMap<String, String>,
    tensors: impl IntoIterator<Item = (&'a str, &'a Tensor)>,
) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    for (k, v) in metadata.iter().filter(|(k, _)| k.as_str() != CHECKSUM_KEY) {
        h.update(k.as_bytes());
        h.update([0]);
        h.update(v.as_bytes());
        h.update([0]);
    }
    let mut sorted: Vec<(&str, &Tensor)> = tensors.into_iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    for (name, t) in sorted {
        h.update(name.as_bytes());
        h.update([0]);
        h.update((t.rows() as u64).to_le_bytes());
        h.update((t.cols() as u64).to_le_bytes());
        for v in t.data() {
            h.update(v.to_le_bytes());
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

struct F32View<'a> {
    shape: [usize; 2],
    data: &'a [f32],
}

impl View for F32View<'_> {
    fn dtype(&self) -> Dtype {
        Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Owned(self.data.iter().flat_map(|v| v.to_le_bytes()).collect())
    }
    fn data_len(&self) -> usize {
        self.data.len() * 4
    }
}

fn format_err(path: &Path, what: impl Into<String>, source: SafeTensorError) -> TensorError {
    TensorError::CheckpointFormat {
        path: path.to_path_buf(),
        what: what.into(),
        source,
    }
}

fn io_err(path: &Path, action: &'static str, source: std::io::Error) -> TensorError {
    TensorError::CheckpointIo {
        path: path.to_path_buf(),
        action,
        source,
    }
}

fn ck(path: &Path, reason: impl Into<String>) -> TensorError {
    TensorError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Writes `tensors` (as `[rows, cols]` F32) and `metadata` to `path` atomically.
pub fn save_tensors(
    path: &Path,
    tensors: &[(&str, &Tensor)],
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let views = tensors.iter().map(|(n, t)| {
        (
            n.to_string(),
            F32View {
                shape: [t.rows(), t.cols()],
                data: t.data(),
            },
        )
    });
    let mut meta: HashMap<String, String> = metadata
        .iter()
        .filter(|(k, _)| k.as_str() != CHECKSUM_KEY)
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    meta.insert(
        CHECKSUM_KEY.into(),
        checksum(metadata, tensors.iter().map(|(n, t)| (*n, *t))),
    );
    let mut bytes =
        safetensors::serialize(views, Some(meta)).map_err(|e| format_err(path, "serialize", e))?;
    canonical_header(&mut bytes).map_err(|e| ck(path, format!("cannot canonicalize: {e}")))?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let file_name = path
        .file_name()
        .ok_or_else(|| ck(path, "not a file path"))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        file_name.to_string_lossy(),
        std::process::id()
    ));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io_err(path, "write", e)
    })
}

/// Rewrites the JSON header of serialized safetensors `bytes` with its keys sorted (same
/// length, the space padding kept). safetensors writes its metadata map in `HashMap` order,
/// so without this two saves of the same tensors differ in their header bytes; with it a
/// file's bytes depend only on its contents (readers order tensors by data offset anyway).
fn canonical_header(bytes: &mut [u8]) -> std::result::Result<(), String> {
    let len_bytes: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or("no header length")?;
    let n = usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|e| e.to_string())?;
    let header = bytes.get(8..8 + n).ok_or("header longer than the file")?;
    let text = std::str::from_utf8(header).map_err(|e| e.to_string())?;
    let mut map: BTreeMap<String, serde_json::Value> =
        serde_json::from_str(text.trim_end()).map_err(|e| e.to_string())?;
    if let Some(meta) = map.get_mut("__metadata__") {
        let sorted: BTreeMap<String, String> =
            serde_json::from_value(meta.take()).map_err(|e| e.to_string())?;
        *meta = serde_json::to_value(sorted).map_err(|e| e.to_string())?;
    }
    let canonical = serde_json::to_string(&map).map_err(|e| e.to_string())?;
    if canonical.len() > n {
        return Err(format!(
            "sorted header has {} bytes, the original {n}",
            canonical.len()
        ));
    }
    bytes[8..8 + canonical.len()].copy_from_slice(canonical.as_bytes());
    bytes[8 + canonical.len()..8 + n].fill(b' ');
    Ok(())
}

/// Named tensors in file order, and the string metadata of a checkpoint.
pub type Loaded = (Vec<(String, Tensor)>, BTreeMap<String, String>);

/// Reads every tensor of a safetensors file (all must be 2-D F32) and its metadata.
pub fn load_tensors(path: &Path) -> Result<Loaded> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, "read", e))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| format_err(path, "not a safetensors file", e))?;
    let (_, header) =
        SafeTensors::read_metadata(&bytes).map_err(|e| format_err(path, "header", e))?;
    let metadata: BTreeMap<String, String> = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    let mut out = Vec::new();
    for name in header.offset_keys() {
        let view = st
            .tensor(&name)
            .map_err(|e| format_err(path, format!("tensor `{name}`"), e))?;
        if view.dtype() != Dtype::F32 {
            return Err(ck(
                path,
                format!("tensor `{name}` has dtype {:?}, expected F32", view.dtype()),
            ));
        }
        let shape = view.shape();
        let (rows, cols) = match *shape {
            [r, c] => (r, c),
            _ => {
                return Err(ck(
                    path,
                    format!("tensor `{name}` has shape {shape:?}, expected 2 dimensions"),
                ));
            }
        };
        let data = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        out.push((name, Tensor::from_vec(rows, cols, data)?));
    }
    let mut metadata = metadata;
    let stored = metadata.remove(CHECKSUM_KEY).ok_or_else(|| {
        ck(
            path,
            "no checksum (not written by this graphop): delete it to recompute",
        )
    })?;
    let actual = checksum(&metadata, out.iter().map(|(n, t)| (n.as_str(), t)));
    if stored != actual {
        return Err(ck(
            path,
            format!(
                "checksum mismatch (stored {stored}, contents {actual}): the file is corrupted"
            ),
        ));
    }
    Ok((out, metadata))
}

/// Matches loaded tensors against expected `(name, shape)` pairs: every expected name must be
/// present with its shape and no other tensor may be in the file. Returns the tensors in the
/// expected order.
pub(crate) fn match_tensors(
    path: &Path,
    loaded: Vec<(String, Tensor)>,
    expected: &[(String, (usize, usize))],
) -> Result<Vec<Tensor>> {
    let mut by_name: HashMap<String, Tensor> = loaded.into_iter().collect();
    let mut out = Vec::with_capacity(expected.len());
    for (name, shape) in expected {
        let t = by_name
            .remove(name)
            .ok_or_else(|| ck(path, format!("tensor `{name}` is missing")))?;
        if t.shape() != *shape {
            return Err(ck(
                path,
                format!(
                    "tensor `{name}` has shape [{}, {}], the model expects [{}, {}]",
                    t.rows(),
                    t.cols(),
                    shape.0,
                    shape.1
                ),
            ));
        }
        out.push(t);
    }
    if !by_name.is_empty() {
        let mut extra: Vec<_> = by_name.into_keys().collect();
        extra.sort();
        return Err(ck(path, format!("unexpected tensors {extra:?}")));
    }
    Ok(out)
}

impl ParamStore {
    /// Saves every parameter under its path, plus `metadata` (and a format tag).
    pub fn save(&self, path: &Path, metadata: &BTreeMap<String, String>) -> Result<()> {
        let mut meta = metadata.clone();
        meta.insert(FORMAT_KEY.into(), "graphop.params.v1".into());
        let tensors: Vec<(&str, &Tensor)> = self.iter().map(|(_, n, t)| (n, t)).collect();
        save_tensors(path, &tensors, &meta)
    }

    /// Loads values saved by [`ParamStore::save`] into this store: the file must hold exactly
    /// the store's parameters with the same shapes (nothing is changed on error). Returns the
    /// metadata.
    pub fn load(&mut self, path: &Path) -> Result<BTreeMap<String, String>> {
        let (loaded, meta) = load_tensors(path)?;
        let expected: Vec<(String, (usize, usize))> = self
            .iter()
            .map(|(_, n, t)| (n.to_string(), t.shape()))
            .collect();
        let values = match_tensors(path, loaded, &expected)?;
        for (id, v) in self.ids().into_iter().zip(values) {
            *self.get_mut(id) = v;
        }
        Ok(meta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(tag: &str) -> std::path::PathBuf {
        let d =
            std::env::temp_dir().join(format!("graphop-tensor-io-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn store() -> ParamStore {
        let mut s = ParamStore::new();
        s.add(
            "enc.layer0.weight",
            Tensor::from_vec(2, 3, vec![1.0, -2.5, 3.25, f32::MIN_POSITIVE, 0.1, -0.0]).unwrap(),
        )
        .unwrap();
        s.add("enc.layer0.bias", Tensor::full(1, 3, 0.5)).unwrap();
        s
    }

    #[test]
    fn the_same_contents_give_the_same_file_bytes() {
        let dir = tmpdir("bytes");
        let s = store();
        let meta: BTreeMap<String, String> = (0..12)
            .map(|k| (format!("key{k}"), format!("value {k}")))
            .collect();
        let files: Vec<Vec<u8>> = (0..4)
            .map(|k| {
                let path = dir.join(format!("p{k}.safetensors"));
                s.save(&path, &meta).unwrap();
                std::fs::read(&path).unwrap()
            })
            .collect();
        for f in &files[1..] {
            assert_eq!(f, &files[0]);
        }
        let (_, back) = load_tensors(&dir.join("p0.safetensors")).unwrap();
        for (k, v) in &meta {
            assert_eq!(back.get(k), Some(v));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn regression_a_flipped_bit_in_a_checkpoint_is_detected() {
        let dir = tmpdir("flip");
        let path = dir.join("p.safetensors");
        let s = store();
        s.save(&path, &BTreeMap::new()).unwrap();
        let clean = std::fs::read(&path).unwrap();
        // The last byte is tensor data; flipping one of its bits keeps a valid safetensors
        // file with a different value.
        let mut bytes = clean.clone();
        *bytes.last_mut().unwrap() ^= 0x04;
        std::fs::write(&path, &bytes).unwrap();
        let err = store().load(&path).unwrap_err().to_string();
        assert!(
            err.contains("checksum mismatch") && err.contains("p.safetensors"),
            "{err}"
        );
        // A metadata value edited in place is caught too.
        let mut edited = clean.clone();
        let at = edited
            .windows(17)
            .position(|w| w == b"graphop.params.v1")
            .unwrap();
        edited[at + 16] = b'2';
        std::fs::write(&path, &edited).unwrap();
        assert!(
            store()
                .load(&path)
                .unwrap_err()
                .to_string()
                .contains("checksum mismatch")
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn round_trip_is_bit_exact_and_keeps_metadata() {
        let dir = tmpdir("rt");
        let path = dir.join("p.safetensors");
        let s = store();
        let mut meta = BTreeMap::new();
        meta.insert("step".to_string(), "42".to_string());
        s.save(&path, &meta).unwrap();
        let mut s2 = store();
        s2.get_mut(s2.ids()[0]).fill_zero();
        let m = s2.load(&path).unwrap();
        assert_eq!(m.get("step").map(String::as_str), Some("42"));
        for id in s.ids() {
            let (a, b) = (s.get(id).data(), s2.get(id).data());
            assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
        assert!(
            !std::fs::read_dir(&dir).unwrap().any(|e| e
                .unwrap()
                .file_name()
                .to_string_lossy()
                .contains(".tmp-"))
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn mismatches_are_reported_by_name() {
        let dir = tmpdir("mm");
        let path = dir.join("p.safetensors");
        store().save(&path, &BTreeMap::new()).unwrap();
        let mut other = ParamStore::new();
        other.add("enc.layer0.weight", Tensor::zeros(3, 2)).unwrap();
        other.add("enc.layer0.bias", Tensor::zeros(1, 3)).unwrap();
        let err = other.load(&path).unwrap_err().to_string();
        assert!(
            err.contains("tensor `enc.layer0.weight` has shape [2, 3], the model expects [3, 2]"),
            "{err}"
        );
        let mut fewer = ParamStore::new();
        fewer.add("enc.layer0.bias", Tensor::zeros(1, 3)).unwrap();
        let err = fewer.load(&path).unwrap_err().to_string();
        assert!(
            err.contains("unexpected tensors [\"enc.layer0.weight\"]"),
            "{err}"
        );
        let mut more = store();
        more.add("head.weight", Tensor::zeros(1, 1)).unwrap();
        let err = more.load(&path).unwrap_err().to_string();
        assert!(err.contains("tensor `head.weight` is missing"), "{err}");
        // A file with an f64 tensor.
        let f64_bytes: Vec<u8> = [1.0f64, 2.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let view =
            safetensors::tensor::TensorView::new(Dtype::F64, vec![1, 2], &f64_bytes).unwrap();
        let bytes = safetensors::serialize([("x", view)], None).unwrap();
        let p64 = dir.join("f64.safetensors");
        std::fs::write(&p64, bytes).unwrap();
        let err = load_tensors(&p64).unwrap_err().to_string();
        assert!(
            err.contains("tensor `x` has dtype F64, expected F32"),
            "{err}"
        );
        std::fs::write(&p64, b"garbage").unwrap();
        assert!(
            load_tensors(&p64)
                .unwrap_err()
                .to_string()
                .contains("not a safetensors file")
        );
        assert!(
            load_tensors(&dir.join("missing.safetensors"))
                .unwrap_err()
                .to_string()
                .contains("cannot read")
        );
        std::fs::remove_dir_all(dir).unwrap();
    }
}
