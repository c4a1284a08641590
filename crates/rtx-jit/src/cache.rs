//! Compiled programs kept across launches, keyed by the module's text and the
//! specialisation, with a log of every compile and why it happened.

use super::*;

/// Why a program was compiled, and what it cost (`rtxc render --explain-recompile`).
#[derive(Clone, Debug)]
pub struct CompileEvent {
    pub program: String,
    pub reason: String,
    pub time: Duration,
}

/// (module fingerprint, program, `xform` is the identity, compiled for the scheduler).
pub(crate) type CacheKey = (u64, ProgId, bool, bool);

/// Compiled programs kept across launches, keyed by the module's text and the
/// specialisation key (whether `xform` is the identity because the scene has no Transform
/// node). Variable values are not part of the key: changing one never recompiles.
#[derive(Default)]
pub struct Cache {
    entries: Mutex<std::collections::HashMap<CacheKey, std::sync::Arc<Compiled>>>,
    /// The continuation form of each module (by the original's fingerprint), with its own
    /// fingerprint.
    split: Mutex<std::collections::HashMap<u64, (Verified, u64)>>,
    events: Mutex<Vec<CompileEvent>>,
    hits: std::sync::atomic::AtomicU64,
}

/// The module's fingerprint: a hash of its printed text.
pub(crate) fn fingerprint(v: &Verified) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    rtx_ir::print_module(v.module()).hash(&mut h);
    h.finish()
}

impl Cache {
    pub fn new() -> Cache {
        Cache::default()
    }

    /// Program `p` compiled for this specialisation, from the cache when it is there.
    pub fn get(
        &self,
        v: &Verified,
        fp: u64,
        p: ProgId,
        no_transforms: bool,
    ) -> Result<std::sync::Arc<Compiled>, JitError> {
        self.get_for(v, fp, p, no_transforms, false)
    }

    /// `v` after `split-continuations`, which the scheduler runs, and its fingerprint.
    pub(crate) fn continuation_form(&self, v: &Verified) -> Result<(Verified, u64), JitError> {
        let fp = fingerprint(v);
        if let Some(x) = self
            .split
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&fp)
        {
            return Ok(x.clone());
        }
        let out = rtx_passes::run(
            v,
            &["split-continuations"],
            &rtx_passes::Options::default(),
            |_, _| {},
        )
        .map_err(|e| JitError(format!("splitting continuations: {e}")))?;
        let sfp = fingerprint(&out.module);
        let x = (out.module, sfp);
        self.split
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(fp, x.clone());
        Ok(x)
    }

    pub(crate) fn get_for(
        &self,
        v: &Verified,
        fp: u64,
        p: ProgId,
        no_transforms: bool,
        scheduled: bool,
    ) -> Result<std::sync::Arc<Compiled>, JitError> {
        let key = (fp, p, no_transforms, scheduled);
        let reason = {
            let entries = self.entries.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(c) = entries.get(&key) {
                self.hits.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                return Ok(c.clone());
            }
            let name = &v.module().program(p).name;
            if entries.contains_key(&(fp, p, !no_transforms, scheduled)) {
                if no_transforms {
                    "the scene no longer has Transform nodes, so `xform` becomes the identity"
                        .to_string()
                } else {
                    "the scene now has Transform nodes, so `xform` reads each hit's transform"
                        .to_string()
                }
            } else if entries.keys().any(|k| k.0 != fp) && !entries.is_empty() {
                format!("the module changed (@{name} is not cached for its new text)")
            } else {
                "first use".to_string()
            }
        };
        let c = std::sync::Arc::new(compile_for(v, p, no_transforms, scheduled, false)?);
        self.events
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(CompileEvent {
                program: v.module().program(p).name.clone(),
                reason,
                time: c.compile_time,
            });
        self.entries
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key, c.clone());
        Ok(c)
    }

    /// Every compile so far, in order.
    pub fn events(&self) -> Vec<CompileEvent> {
        self.events
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// How many requests the cache answered without compiling.
    pub fn hits(&self) -> u64 {
        self.hits.load(std::sync::atomic::Ordering::Relaxed)
    }
}
