//! The file format: safetensors arrays, the JSON metadata and the checksum.

use super::*;

pub(super) struct Array {
    name: String,
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

pub(super) fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
pub(super) fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
pub(super) fn i64_bytes(v: impl IntoIterator<Item = usize>) -> Vec<u8> {
    v.into_iter()
        .flat_map(|x| (x as i64).to_le_bytes())
        .collect()
}
pub(super) fn u64_bytes(v: &[u64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

pub(super) fn push(
    out: &mut Vec<Array>,
    name: String,
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
) {
    out.push(Array {
        name,
        dtype,
        shape,
        bytes,
    });
}

impl SegmentArrays {
    /// Every array of the segments under `prefix`: the trajectories, then the static graph.
    pub(super) fn arrays(&self, prefix: &str, out: &mut Vec<Array>) {
        self.trajectory_arrays(prefix, out);
        self.static_arrays(prefix, out);
    }

    /// Features, actions, rewards, health, `qpos`, `qvel` and observations per step.
    pub(super) fn trajectory_arrays(&self, prefix: &str, out: &mut Vec<Array>) {
        let (s, l, k) = (self.segments, self.steps, self.steps + 1);
        let p = |n: &str| format!("{prefix}{n}");
        push(
            out,
            p("node_features"),
            Dtype::F32,
            vec![s, k, self.n_nodes, NODE_FEATURE_DIM],
            f32_bytes(&self.node_features),
        );
        push(
            out,
            p("edge_features"),
            Dtype::F32,
            vec![s, k, self.n_edges, EDGE_FEATURE_DIM],
            f32_bytes(&self.edge_features),
        );
        push(
            out,
            p("actions"),
            Dtype::F64,
            vec![s, l, self.action_dim],
            f64_bytes(&self.actions),
        );
        push(
            out,
            p("rewards"),
            Dtype::F64,
            vec![s, l],
            f64_bytes(&self.rewards),
        );
        push(
            out,
            p("healthy"),
            Dtype::U8,
            vec![s, k],
            self.healthy.iter().map(|&h| u8::from(h)).collect(),
        );
        push(
            out,
            p("qpos"),
            Dtype::F64,
            vec![s, k, self.nq],
            f64_bytes(&self.qpos),
        );
        push(
            out,
            p("qvel"),
            Dtype::F64,
            vec![s, k, self.nv],
            f64_bytes(&self.qvel),
        );
        push(
            out,
            p("observations"),
            Dtype::F64,
            vec![s, k, self.obs_dim],
            f64_bytes(&self.observations),
        );
    }

    /// The static graph: node and edge attributes, edges, actuator edges, node types, root.
    pub(super) fn static_arrays(&self, prefix: &str, out: &mut Vec<Array>) {
        let p = |n: &str| format!("{prefix}{n}");
        let t = self.statics.topology();
        push(
            out,
            p("static/node_attrs"),
            Dtype::F32,
            vec![t.num_nodes(), NODE_STATIC_DIM],
            f32_bytes(self.statics.node_attrs()),
        );
        push(
            out,
            p("static/edge_attrs"),
            Dtype::F32,
            vec![t.edges().len(), EDGE_STATIC_DIM],
            f32_bytes(self.statics.edge_attrs()),
        );
        push(
            out,
            p("static/edges"),
            Dtype::I64,
            vec![t.edges().len(), 2],
            i64_bytes(t.edges().iter().flat_map(|&(a, b)| [a, b])),
        );
        push(
            out,
            p("static/actuator_edges"),
            Dtype::I64,
            vec![t.actuator_edges().len()],
            i64_bytes(t.actuator_edges().iter().copied()),
        );
        push(
            out,
            p("static/node_type"),
            Dtype::I64,
            vec![t.num_nodes()],
            i64_bytes(t.node_type().iter().copied()),
        );
        push(
            out,
            p("static/root_and_types"),
            Dtype::I64,
            vec![2],
            i64_bytes([t.root(), t.num_types()]),
        );
        // Only a graph with welds has the array, so the other families' files are unchanged.
        if !t.welds().is_empty() {
            push(
                out,
                p("static/welds"),
                Dtype::I64,
                vec![t.welds().len()],
                i64_bytes(t.welds().iter().copied()),
            );
        }
    }
}

pub(super) fn checksum(
    meta_json: &str,
    arrays: &mut [(String, Dtype, Vec<usize>, &[u8])],
) -> String {
    arrays.sort_by(|a, b| a.0.cmp(&b.0));
    let mut h = Sha256::new();
    h.update((meta_json.len() as u64).to_le_bytes());
    h.update(meta_json.as_bytes());
    for (name, dtype, shape, bytes) in arrays.iter() {
        h.update((name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
        h.update(format!("{dtype:?}").as_bytes());
        for d in shape {
            h.update((*d as u64).to_le_bytes());
        }
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

pub(super) const META_KEY: &str = "graphop.metadata";
pub(super) const CHECKSUM_KEY: &str = "graphop.checksum";

pub(super) fn encode(meta: &DatasetMeta, arrays: Vec<Array>) -> Vec<u8> {
    let meta_json = serde_json::to_string(meta).expect("metadata always serializes");
    let mut views: Vec<(String, Dtype, Vec<usize>, &[u8])> = arrays
        .iter()
        .map(|a| (a.name.clone(), a.dtype, a.shape.clone(), a.bytes.as_slice()))
        .collect();
    let sum = checksum(&meta_json, &mut views);
    let info = HashMap::from([
        (META_KEY.to_string(), meta_json),
        (CHECKSUM_KEY.to_string(), sum),
    ]);
    let tensors: Vec<(String, safetensors::tensor::TensorView<'_>)> = arrays
        .iter()
        .map(|a| {
            let view = safetensors::tensor::TensorView::new(a.dtype, a.shape.clone(), &a.bytes)
                .expect("shapes match the data by construction");
            (a.name.clone(), view)
        })
        .collect();
    let mut bytes =
        safetensors::serialize(tensors, Some(info)).expect("a dataset always serializes");
    sort_header(&mut bytes);
    bytes
}

/// safetensors writes its metadata map in `HashMap` order, which differs between processes;
/// the header re-serialized through serde_json's key-sorted map (same length, the space
/// padding kept) makes a file's bytes a function of its contents only.
pub(super) fn sort_header(bytes: &mut [u8]) {
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("an 8-byte length")) as usize;
    let text = std::str::from_utf8(&bytes[8..8 + n]).expect("safetensors writes UTF-8");
    let header: serde_json::Value =
        serde_json::from_str(text.trim_end()).expect("safetensors writes JSON");
    let sorted = serde_json::to_string(&header).expect("JSON serializes");
    bytes[8..8 + sorted.len()].copy_from_slice(sorted.as_bytes());
    bytes[8 + sorted.len()..8 + n].fill(b' ');
}

/// A parsed, checksum-verified dataset file.
pub(super) struct Decoded<'a> {
    path: PathBuf,
    meta: DatasetMeta,
    tensors: SafeTensors<'a>,
}

pub(super) fn decode<'a>(path: &Path, bytes: &'a [u8]) -> Result<Decoded<'a>, SplitsError> {
    let corrupt = |reason: String| SplitsError::CorruptDataset {
        path: path.to_path_buf(),
        reason,
    };
    let (_, header) =
        SafeTensors::read_metadata(bytes).map_err(|e| corrupt(format!("safetensors: {e}")))?;
    let info = header
        .metadata()
        .as_ref()
        .ok_or_else(|| corrupt("no metadata header".into()))?;
    let meta_json = info
        .get(META_KEY)
        .ok_or_else(|| corrupt(format!("no `{META_KEY}`")))?;
    let stored = info
        .get(CHECKSUM_KEY)
        .ok_or_else(|| corrupt(format!("no `{CHECKSUM_KEY}`")))?;
    let tensors =
        SafeTensors::deserialize(bytes).map_err(|e| corrupt(format!("safetensors: {e}")))?;
    let mut views: Vec<(String, Dtype, Vec<usize>, &[u8])> = tensors
        .iter()
        .map(|(n, v)| (n.to_string(), v.dtype(), v.shape().to_vec(), v.data()))
        .collect();
    let actual = checksum(meta_json, &mut views);
    if &actual != stored {
        return Err(corrupt(format!(
            "checksum mismatch (stored {stored}, computed {actual})"
        )));
    }
    let meta: DatasetMeta =
        serde_json::from_str(meta_json).map_err(|e| corrupt(format!("metadata: {e}")))?;
    if meta.format != FORMAT {
        return Err(corrupt(format!(
            "format `{}`, expected `{FORMAT}`",
            meta.format
        )));
    }
    Ok(Decoded {
        path: path.to_path_buf(),
        meta,
        tensors,
    })
}

impl Decoded<'_> {
    pub(super) fn corrupt(&self, reason: String) -> SplitsError {
        SplitsError::CorruptDataset {
            path: self.path.clone(),
            reason,
        }
    }

    pub(super) fn raw(
        &self,
        name: &str,
        dtype: Dtype,
        shape: &[usize],
    ) -> Result<&[u8], SplitsError> {
        let t = self
            .tensors
            .tensor(name)
            .map_err(|e| self.corrupt(format!("tensor `{name}`: {e}")))?;
        if t.dtype() != dtype || t.shape() != shape {
            return Err(self.corrupt(format!(
                "tensor `{name}` is {:?} {:?}, expected {dtype:?} {shape:?}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok(t.data())
    }

    pub(super) fn shape(&self, name: &str) -> Result<Vec<usize>, SplitsError> {
        Ok(self
            .tensors
            .tensor(name)
            .map_err(|e| self.corrupt(format!("tensor `{name}`: {e}")))?
            .shape()
            .to_vec())
    }

    pub(super) fn f32s(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, SplitsError> {
        Ok(self
            .raw(name, Dtype::F32, shape)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect())
    }
    pub(super) fn f64s(&self, name: &str, shape: &[usize]) -> Result<Vec<f64>, SplitsError> {
        Ok(self
            .raw(name, Dtype::F64, shape)?
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect())
    }
    pub(super) fn u64s(&self, name: &str, shape: &[usize]) -> Result<Vec<u64>, SplitsError> {
        Ok(self
            .raw(name, Dtype::U64, shape)?
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect())
    }
    pub(super) fn indices(&self, name: &str, shape: &[usize]) -> Result<Vec<usize>, SplitsError> {
        self.raw(name, Dtype::I64, shape)?
            .chunks_exact(8)
            .map(|c| {
                let v = i64::from_le_bytes(c.try_into().expect("8 bytes"));
                usize::try_from(v).map_err(|_| self.corrupt(format!("`{name}` holds {v}")))
            })
            .collect()
    }

    pub(super) fn segments(&self, prefix: &str) -> Result<SegmentArrays, SplitsError> {
        let p = |n: &str| format!("{prefix}{n}");
        let nf = self.shape(&p("node_features"))?;
        let ef = self.shape(&p("edge_features"))?;
        let act = self.shape(&p("actions"))?;
        let qp = self.shape(&p("qpos"))?;
        let qv = self.shape(&p("qvel"))?;
        let ob = self.shape(&p("observations"))?;
        let [s, k, n, _] = nf[..] else {
            return Err(self.corrupt("node_features is not 4-D".into()));
        };
        let (Some(&e), Some(&a), Some(&nq), Some(&nv), Some(&od)) =
            (ef.get(2), act.get(2), qp.get(2), qv.get(2), ob.get(2))
        else {
            return Err(self.corrupt("arrays are not 3-D".into()));
        };
        if k == 0 {
            return Err(self.corrupt("segments have no states".into()));
        }
        let l = k - 1;
        let healthy = self.raw(&p("healthy"), Dtype::U8, &[s, k])?;
        if let Some(bad) = healthy.iter().find(|&&h| h > 1) {
            return Err(self.corrupt(format!("healthy flag {bad}")));
        }
        let edges = self.indices(&p("static/edges"), &[e, 2])?;
        let rt = self.indices(&p("static/root_and_types"), &[2])?;
        let topology = Topology::new(
            n,
            edges.chunks_exact(2).map(|c| (c[0], c[1])).collect(),
            self.indices(&p("static/actuator_edges"), &[a])?,
            rt[0],
            self.indices(&p("static/node_type"), &[n])?,
            rt[1],
        )
        .map_err(|err| self.corrupt(format!("static graph: {err}")))?;
        let topology = match self.tensors.tensor(&p("static/welds")) {
            Ok(w) => {
                let welds = self.indices(&p("static/welds"), &[w.shape()[0]])?;
                topology
                    .with_welds(welds)
                    .map_err(|err| self.corrupt(format!("static graph: {err}")))?
            }
            Err(_) => topology,
        };
        let statics = StaticGraph::new(
            topology,
            self.f32s(&p("static/node_attrs"), &[n, NODE_STATIC_DIM])?,
            self.f32s(&p("static/edge_attrs"), &[e, EDGE_STATIC_DIM])?,
        )
        .map_err(|err| self.corrupt(format!("static graph: {err}")))?;
        Ok(SegmentArrays {
            segments: s,
            steps: l,
            n_nodes: n,
            n_edges: e,
            action_dim: a,
            obs_dim: od,
            nq,
            nv,
            node_features: self.f32s(&p("node_features"), &[s, k, n, NODE_FEATURE_DIM])?,
            edge_features: self.f32s(&p("edge_features"), &[s, k, e, EDGE_FEATURE_DIM])?,
            actions: self.f64s(&p("actions"), &[s, l, a])?,
            rewards: self.f64s(&p("rewards"), &[s, l])?,
            healthy: healthy.iter().map(|&h| h == 1).collect(),
            qpos: self.f64s(&p("qpos"), &[s, k, nq])?,
            qvel: self.f64s(&p("qvel"), &[s, k, nv])?,
            observations: self.f64s(&p("observations"), &[s, k, od])?,
            statics,
        })
    }
}

pub(super) fn read(path: &Path) -> Result<Vec<u8>, SplitsError> {
    std::fs::read(path).map_err(|source| SplitsError::DatasetIo {
        path: path.to_path_buf(),
        source,
    })
}

pub(super) fn write(path: &Path, bytes: &[u8]) -> Result<(), SplitsError> {
    // Not flushed to disk: a file torn by a system crash fails its checksum and is collected
    // again, and skipping the flush keeps the pipeline at the simulator's rate.
    write_atomic_with(path, bytes, false).map_err(|source| SplitsError::DatasetIo {
        path: path.to_path_buf(),
        source,
    })
}

/// Appends the per-segment seeds and policy indices that variant and pair files both store.
pub(super) fn push_provenance(arrays: &mut Vec<Array>, seeds: &[u64], policy: &[u64]) {
    push(
        arrays,
        "seeds".into(),
        Dtype::U64,
        vec![seeds.len()],
        u64_bytes(seeds),
    );
    push(
        arrays,
        "policy".into(),
        Dtype::U64,
        vec![policy.len()],
        u64_bytes(policy),
    );
}

impl VariantDataset {
    /// The file bytes (safetensors with metadata and checksum).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut arrays = Vec::new();
        self.data.arrays("", &mut arrays);
        push_provenance(&mut arrays, &self.seeds, &self.policy);
        encode(&self.meta, arrays)
    }

    /// Parses and verifies file bytes (`path` names the file in errors).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<VariantDataset, SplitsError> {
        let d = decode(path, bytes)?;
        if d.meta.variants.len() != 1 {
            return Err(d.corrupt("a variant file must name one variant".into()));
        }
        let data = d.segments("")?;
        Ok(VariantDataset {
            seeds: d.u64s("seeds", &[data.segments])?,
            policy: d.u64s("policy", &[data.segments])?,
            meta: d.meta.clone(),
            data,
        })
    }

    /// Writes the file atomically.
    pub fn save(&self, path: &Path) -> Result<(), SplitsError> {
        write(path, &self.to_bytes())
    }

    /// Reads and verifies a file.
    pub fn load(path: &Path) -> Result<VariantDataset, SplitsError> {
        VariantDataset::from_bytes(path, &read(path)?)
    }

    /// The variant's identity.
    pub fn info(&self) -> &VariantInfo {
        &self.meta.variants[0]
    }
}

impl PairDataset {
    /// The file bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut arrays = Vec::new();
        self.first.arrays("a/", &mut arrays);
        self.second.arrays("b/", &mut arrays);
        push_provenance(&mut arrays, &self.seeds, &self.policy);
        for (name, values) in [
            ("origin_segment", &self.origin_segment),
            ("origin_step", &self.origin_step),
        ] {
            let shape = vec![values.len()];
            push(
                &mut arrays,
                name.into(),
                Dtype::U64,
                shape,
                u64_bytes(values),
            );
        }
        encode(&self.meta, arrays)
    }

    /// Parses and verifies file bytes.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<PairDataset, SplitsError> {
        let d = decode(path, bytes)?;
        if d.meta.variants.len() != 2 {
            return Err(d.corrupt("a pair file must name two variants".into()));
        }
        let first = d.segments("a/")?;
        let second = d.segments("b/")?;
        if (first.segments, first.steps, first.action_dim)
            != (second.segments, second.steps, second.action_dim)
        {
            return Err(d.corrupt("the two sides of a pair differ in shape".into()));
        }
        Ok(PairDataset {
            seeds: d.u64s("seeds", &[first.segments])?,
            policy: d.u64s("policy", &[first.segments])?,
            origin_segment: d.u64s("origin_segment", &[first.segments])?,
            origin_step: d.u64s("origin_step", &[first.segments])?,
            meta: d.meta.clone(),
            first,
            second,
        })
    }

    /// Writes the file atomically.
    pub fn save(&self, path: &Path) -> Result<(), SplitsError> {
        write(path, &self.to_bytes())
    }

    /// Reads and verifies a file.
    pub fn load(path: &Path) -> Result<PairDataset, SplitsError> {
        PairDataset::from_bytes(path, &read(path)?)
    }
}
