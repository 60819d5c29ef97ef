//! Export for Python users: D4RL-style `.npz` files (a zip archive of `.npy` arrays, stored
//! uncompressed) that `numpy.load` opens as is.
//!
//! Keys: `observations`, `next_observations`, `actions`, `rewards` (float32), `terminals`,
//! `timeouts` (bool), `infos/qpos`, `infos/qvel` (float64, the full state before the step),
//! `infos/healthy` (bool, the state before the step), `infos/variant`, `infos/segment`
//! (int32), and `variant_ids` (unicode, one per variant). One row per transition; every
//! segment of every variant is a separate episode whose last transition is a timeout. Data
//! are collected with health termination off, so `terminals` marks where gymnasium would have
//! terminated (the task's health rule at the next state) and the segment continues past it.

use graphop_sim::TaskSpec;

use crate::dataset::VariantDataset;
use crate::error::SplitsError;

/// The element type of an `.npy` array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NpyType {
    /// `<f4`.
    F32,
    /// `<f8`.
    F64,
    /// `<i4`.
    I32,
    /// `|b1`.
    Bool,
    /// `<U{n}`: fixed-width UTF-32 strings of `n` characters.
    Unicode(usize),
}

impl NpyType {
    fn descr(self) -> String {
        match self {
            NpyType::F32 => "<f4".into(),
            NpyType::F64 => "<f8".into(),
            NpyType::I32 => "<i4".into(),
            NpyType::Bool => "|b1".into(),
            NpyType::Unicode(n) => format!("<U{n}"),
        }
    }

    fn size(self) -> usize {
        match self {
            NpyType::F32 | NpyType::I32 => 4,
            NpyType::F64 => 8,
            NpyType::Bool => 1,
            NpyType::Unicode(n) => 4 * n,
        }
    }
}

/// One named array: little-endian C-order bytes of `shape`.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// The key in the archive (`infos/qpos` is stored as `infos/qpos.npy`).
    pub name: String,
    /// Element type.
    pub dtype: NpyType,
    /// Shape.
    pub shape: Vec<usize>,
    /// Raw data.
    pub data: Vec<u8>,
}

impl NpyArray {
    /// A float32 array.
    pub fn f32(name: &str, shape: Vec<usize>, values: impl IntoIterator<Item = f32>) -> NpyArray {
        NpyArray::raw(
            name,
            NpyType::F32,
            shape,
            values.into_iter().flat_map(f32::to_le_bytes).collect(),
        )
    }
    /// A float64 array.
    pub fn f64(name: &str, shape: Vec<usize>, values: impl IntoIterator<Item = f64>) -> NpyArray {
        NpyArray::raw(
            name,
            NpyType::F64,
            shape,
            values.into_iter().flat_map(f64::to_le_bytes).collect(),
        )
    }
    /// An int32 array.
    pub fn i32(name: &str, shape: Vec<usize>, values: impl IntoIterator<Item = i32>) -> NpyArray {
        NpyArray::raw(
            name,
            NpyType::I32,
            shape,
            values.into_iter().flat_map(i32::to_le_bytes).collect(),
        )
    }
    /// A bool array.
    pub fn bool(name: &str, shape: Vec<usize>, values: impl IntoIterator<Item = bool>) -> NpyArray {
        NpyArray::raw(
            name,
            NpyType::Bool,
            shape,
            values.into_iter().map(u8::from).collect(),
        )
    }
    /// A 1-D array of strings, padded to the longest one.
    pub fn strings(name: &str, values: &[String]) -> NpyArray {
        let width = values
            .iter()
            .map(|s| s.chars().count())
            .max()
            .unwrap_or(0)
            .max(1);
        let mut data = Vec::with_capacity(values.len() * width * 4);
        for s in values {
            let n = s.chars().count();
            for c in s.chars().chain(std::iter::repeat_n('\0', width - n)) {
                data.extend_from_slice(&u32::from(c).to_le_bytes());
            }
        }
        NpyArray::raw(name, NpyType::Unicode(width), vec![values.len()], data)
    }

    fn raw(name: &str, dtype: NpyType, shape: Vec<usize>, data: Vec<u8>) -> NpyArray {
        debug_assert_eq!(data.len(), shape.iter().product::<usize>() * dtype.size());
        NpyArray {
            name: name.to_string(),
            dtype,
            shape,
            data,
        }
    }

    /// The `.npy` file (format version 1.0): magic, header dict padded to 64 bytes, data.
    pub fn to_npy(&self) -> Vec<u8> {
        let shape = match self.shape.len() {
            1 => format!("({},)", self.shape[0]),
            _ => format!(
                "({})",
                self.shape
                    .iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut header = format!(
            "{{'descr': '{}', 'fortran_order': False, 'shape': {shape}, }}",
            self.dtype.descr()
        );
        let unpadded = 10 + header.len() + 1;
        header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
        header.push('\n');
        let mut out = Vec::with_capacity(10 + header.len() + self.data.len());
        out.extend_from_slice(b"\x93NUMPY\x01\x00");
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(&self.data);
        out
    }
}

/// CRC-32 (IEEE 802.3, as zip uses it).
pub fn crc32(bytes: &[u8]) -> u32 {
    static TABLE: std::sync::OnceLock<[u32; 256]> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let mut t = [0u32; 256];
        for (i, entry) in t.iter_mut().enumerate() {
            let mut c = i as u32;
            for _ in 0..8 {
                c = if c & 1 == 1 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
            *entry = c;
        }
        t
    });
    !bytes.iter().fold(!0u32, |c, &b| {
        table[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8)
    })
}

/// A store-only zip archive of the arrays as `<name>.npy` (what `numpy.savez` writes).
/// Errors when the archive would need zip64 (an entry or the archive beyond 4 GiB).
pub fn to_npz(arrays: &[NpyArray]) -> Result<Vec<u8>, SplitsError> {
    let too_big = || SplitsError::Request("npz archive beyond 4 GiB (zip64 is not written)".into());
    let u32_of = |n: usize| u32::try_from(n).map_err(|_| too_big());
    let mut out = Vec::new();
    let mut central = Vec::new();
    for a in arrays {
        let name = format!("{}.npy", a.name);
        let data = a.to_npy();
        let crc = crc32(&data);
        let offset = u32_of(out.len())?;
        let size = u32_of(data.len())?;
        let name_len = u16::try_from(name.len()).map_err(|_| too_big())?;
        // Local file header.
        out.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        out.extend_from_slice(&20u16.to_le_bytes()); // version needed
        out.extend_from_slice(&0u16.to_le_bytes()); // flags
        out.extend_from_slice(&0u16.to_le_bytes()); // stored
        out.extend_from_slice(&0u16.to_le_bytes()); // time
        out.extend_from_slice(&0x21u16.to_le_bytes()); // date 1980-01-01
        out.extend_from_slice(&crc.to_le_bytes());
        out.extend_from_slice(&size.to_le_bytes());
        out.extend_from_slice(&size.to_le_bytes());
        out.extend_from_slice(&name_len.to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes()); // extra
        out.extend_from_slice(name.as_bytes());
        out.extend_from_slice(&data);
        // Central directory entry.
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&20u16.to_le_bytes()); // made by
        central.extend_from_slice(&20u16.to_le_bytes()); // needed
        central.extend_from_slice(&0u16.to_le_bytes());
        central.extend_from_slice(&0u16.to_le_bytes());
        central.extend_from_slice(&0u16.to_le_bytes());
        central.extend_from_slice(&0x21u16.to_le_bytes());
        central.extend_from_slice(&crc.to_le_bytes());
        central.extend_from_slice(&size.to_le_bytes());
        central.extend_from_slice(&size.to_le_bytes());
        central.extend_from_slice(&name_len.to_le_bytes());
        central.extend_from_slice(&[0; 2 + 2 + 2 + 2 + 4]); // extra, comment, disk, attrs
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(name.as_bytes());
    }
    let cd_offset = u32_of(out.len())?;
    let cd_size = u32_of(central.len())?;
    let entries = u16::try_from(arrays.len()).map_err(|_| too_big())?;
    out.extend_from_slice(&central);
    out.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    out.extend_from_slice(&[0; 4]); // disk numbers
    out.extend_from_slice(&entries.to_le_bytes());
    out.extend_from_slice(&entries.to_le_bytes());
    out.extend_from_slice(&cd_size.to_le_bytes());
    out.extend_from_slice(&cd_offset.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes()); // comment
    Ok(out)
}

/// The D4RL-style arrays of the datasets (all of one family), see the module docs.
#[allow(clippy::cast_possible_truncation)] // D4RL stores float32 observations and rewards
pub fn d4rl_arrays(
    spec: &TaskSpec,
    datasets: &[&VariantDataset],
) -> Result<Vec<NpyArray>, SplitsError> {
    let Some(first) = datasets.first() else {
        return Err(SplitsError::Request("no datasets to export".into()));
    };
    let dims = |d: &VariantDataset| (d.data.obs_dim, d.data.action_dim, d.data.nq, d.data.nv);
    if let Some(other) = datasets.iter().find(|d| dims(d) != dims(first)) {
        return Err(SplitsError::Request(format!(
            "variant {} has dimensions {:?}, variant {} {:?}",
            other.info().id,
            dims(other),
            first.info().id,
            dims(first)
        )));
    }
    let (od, a, nq, nv) = dims(first);
    let total: usize = datasets
        .iter()
        .map(|d| d.data.segments * d.data.steps)
        .sum();
    let (mut obs, mut next, mut act, mut rew) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut term, mut timeout, mut qpos, mut qvel) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut healthy, mut variant, mut segment) = (Vec::new(), Vec::new(), Vec::new());
    for (vi, d) in datasets.iter().enumerate() {
        let x = &d.data;
        let k = x.states();
        for s in 0..x.segments {
            for t in 0..x.steps {
                let r = s * k + t;
                obs.extend(
                    x.observations[r * od..(r + 1) * od]
                        .iter()
                        .map(|&v| v as f32),
                );
                next.extend(
                    x.observations[(r + 1) * od..(r + 2) * od]
                        .iter()
                        .map(|&v| v as f32),
                );
                let st = s * x.steps + t;
                act.extend(x.actions[st * a..(st + 1) * a].iter().map(|&v| v as f32));
                rew.push(x.rewards[st] as f32);
                let terminal = spec.terminated(x.healthy[r + 1], true);
                term.push(terminal);
                timeout.push(t + 1 == x.steps && !terminal);
                qpos.extend_from_slice(&x.qpos[r * nq..(r + 1) * nq]);
                qvel.extend_from_slice(&x.qvel[r * nv..(r + 1) * nv]);
                healthy.push(x.healthy[r]);
                variant.push(vi as i32);
                segment.push(s as i32);
            }
        }
    }
    let ids: Vec<String> = datasets.iter().map(|d| d.info().id.clone()).collect();
    Ok(vec![
        NpyArray::f32("observations", vec![total, od], obs),
        NpyArray::f32("next_observations", vec![total, od], next),
        NpyArray::f32("actions", vec![total, a], act),
        NpyArray::f32("rewards", vec![total], rew),
        NpyArray::bool("terminals", vec![total], term),
        NpyArray::bool("timeouts", vec![total], timeout),
        NpyArray::f64("infos/qpos", vec![total, nq], qpos),
        NpyArray::f64("infos/qvel", vec![total, nv], qvel),
        NpyArray::bool("infos/healthy", vec![total], healthy),
        NpyArray::i32("infos/variant", vec![total], variant),
        NpyArray::i32("infos/segment", vec![total], segment),
        NpyArray::strings("variant_ids", &ids),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Datasets;
    use crate::dataset::tests::{temp_dir, tiny_config, tiny_set};
    use crate::variant::Split;

    #[test]
    fn crc_and_npy_header_follow_the_formats() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        let a = NpyArray::f32("x", vec![2, 3], (0..6).map(|i| i as f32));
        let npy = a.to_npy();
        assert_eq!(&npy[..8], b"\x93NUMPY\x01\x00");
        let hlen = u16::from_le_bytes([npy[8], npy[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let header = std::str::from_utf8(&npy[10..10 + hlen]).unwrap();
        assert!(header.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }"));
        assert!(header.ends_with('\n'));
        assert_eq!(&npy[10 + hlen..], a.data.as_slice());
        let one = NpyArray::bool("b", vec![3], [true, false, true]).to_npy();
        assert!(
            std::str::from_utf8(&one[10..74])
                .unwrap()
                .contains("'shape': (3,)")
        );
        let s = NpyArray::strings("s", &["ab".into(), "c".into()]);
        assert_eq!(s.dtype, NpyType::Unicode(2));
        assert_eq!(s.data.len(), 2 * 2 * 4);
    }

    /// Reads back the archive's central directory and checks every entry's offset, size and
    /// CRC against the local data.
    #[test]
    fn d4rl_archive_is_a_consistent_store_only_zip() {
        let (fm, set) = tiny_set("hopper");
        let dir = temp_dir("npz");
        let data = Datasets::ensure(&dir, &fm, &set, &[Split::Train], &tiny_config()).unwrap();
        let train: Vec<&VariantDataset> = data.split(Split::Train).collect();
        let arrays = d4rl_arrays(&graphop_sim::Task::Hopper.spec(), &train).unwrap();
        let obs = arrays.iter().find(|a| a.name == "observations").unwrap();
        assert_eq!(obs.shape, [3 * 3 * 6, 11]);
        let timeouts = arrays.iter().find(|a| a.name == "timeouts").unwrap();
        let terminals = arrays.iter().find(|a| a.name == "terminals").unwrap();
        let ends = timeouts.data.iter().zip(&terminals.data).skip(5).step_by(6);
        assert!(
            ends.clone().all(|(t, d)| t + d == 1),
            "every segment ends once"
        );
        let zip = to_npz(&arrays).unwrap();
        let end = zip.len() - 22;
        assert_eq!(&zip[end..end + 4], &0x0605_4b50u32.to_le_bytes());
        let rd16 = |i: usize| u16::from_le_bytes([zip[i], zip[i + 1]]) as usize;
        let rd32 = |i: usize| u32::from_le_bytes(zip[i..i + 4].try_into().unwrap()) as usize;
        assert_eq!(rd16(end + 10), arrays.len());
        let mut at = rd32(end + 16);
        for a in &arrays {
            assert_eq!(rd32(at), 0x0201_4b50);
            let (crc, size, name_len, offset) =
                (rd32(at + 16), rd32(at + 20), rd16(at + 28), rd32(at + 42));
            let name = std::str::from_utf8(&zip[at + 46..at + 46 + name_len]).unwrap();
            assert_eq!(name, format!("{}.npy", a.name));
            let local_name = rd16(offset + 26);
            let body = &zip[offset + 30 + local_name..offset + 30 + local_name + size];
            assert_eq!(crc32(body) as usize, crc);
            assert_eq!(body, a.to_npy().as_slice());
            at += 46 + name_len;
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
