//! The Python extension module `lavl._lavl`: [`lavl_runtime`] behind a `Policy` class, numpy
//! arrays in and out (see `python/README.md`; `lavl/__init__.py` re-exports it and
//! `lavl/_lavl.pyi` types it).
//!
//! - Inputs are any array-like of numbers; a C-contiguous float32 array is read in place, any
//!   other is converted once by numpy. Outputs are new float32 arrays written by the runtime
//!   directly, or the caller's `out=` array.
//! - Errors: a blob the loader refuses raises `lavl.LoadError` and a refused step
//!   `lavl.StepError` (both `ValueError`s), with the runtime's `Display` text as the message and
//!   the variant's name as `kind`.
//! - The `*_batch` calls run every row with the GIL released.

use std::mem::ManuallyDrop;
use std::path::PathBuf;

use lavl_runtime::blob::DType;
use lavl_runtime::{
    Kernels, LoadError as RtLoadError, Model, Policy as RtPolicy, PolicyKind,
    StepError as RtStepError,
};
use numpy::{
    AllowTypeChange, IxDyn, PyArrayDyn, PyArrayLikeDyn, PyArrayMethods, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};

pyo3::create_exception!(
    lavl,
    LoadError,
    PyValueError,
    "A model blob the runtime refused; the message is the runtime's, `kind` its variant."
);
pyo3::create_exception!(
    lavl,
    StepError,
    PyValueError,
    "A call the runtime refused (wrong length, NaN input, missing network, overflow); `kind` is \
     the variant, `row` the batch row (None for a single call)."
);

mod variant;
use variant::variant;

fn load_error(py: Python<'_>, e: RtLoadError) -> PyErr {
    let err = LoadError::new_err(e.to_string());
    // Setting an attribute on a fresh exception instance cannot fail in practice; if it did, the
    // exception would still carry the message.
    let _ = err.value(py).setattr("kind", variant(&e));
    err
}

fn step_error(py: Python<'_>, e: RtStepError, row: Option<usize>) -> PyErr {
    let err = StepError::new_err(e.to_string());
    let value = err.value(py);
    let _ = value.setattr("kind", variant(&e));
    let _ = value.setattr("row", row);
    // The message stays exactly the runtime's; a note (shown in tracebacks, Python 3.11+) names
    // the batch row.
    if let Some(r) = row
        && value.hasattr("add_note").unwrap_or(false)
    {
        let _ = value.call_method1("add_note", (format!("in row {r} of the batch"),));
    }
    err
}

/// A model, the policy that steps it and the weight storage both borrow: one allocation each,
/// freed together. The runtime's types borrow (`Model<'a>` its weights, `Policy<'m, 'a>` its
/// model) so that a controller can keep them in static memory; here they live on the heap behind
/// raw pointers, which is what makes this struct self-referential and its `Drop` ordered.
struct Owned {
    policy: ManuallyDrop<RtPolicy<'static, 'static>>,
    model: *mut Model<'static>,
    storage: *mut [f32],
}

// What the `Send` and `Sync` claims below rest on, checked by the compiler.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<Model<'static>>();
    send_sync::<RtPolicy<'static, 'static>>();
};

// SAFETY: `Owned` exclusively owns the storage and the model its pointers name (nothing else
// holds them); `Model` and `Policy` are plain data (slices, numbers, CPU-feature tokens), Send
// and Sync themselves, so moving `Owned` to another thread or sharing `&Owned` (which only reads
// the model) is as safe as for those types.
unsafe impl Send for Owned {}
// SAFETY: see `Send`: `&Owned` gives only shared reads of the model.
unsafe impl Sync for Owned {}

impl Owned {
    /// Validates `blob` and copies its weights into storage of our own (any alignment of the
    /// Python bytes works, and the copy starts on a cache line: `Model::load_into`), on the kernel
    /// set `kernels` (`Kernels::best()` unless pinned, as `Model::from_bytes` picks).
    fn load(blob: &[u8], kernels: Option<Kernels>, replan_every: u32) -> Result<Owned, Failure> {
        let need = Model::weights_len(blob).map_err(Failure::Load)?;
        let storage: *mut [f32] = Box::into_raw(vec![0.0f32; need].into_boxed_slice());
        // SAFETY: `storage` is a live allocation that only this model will borrow; it is freed in
        // `Drop` (or below, on failure) after the last use of the model.
        let slots: &'static mut [f32] = unsafe { &mut *storage };
        let mut model = match Model::load_into(blob, slots) {
            Ok(m) => m,
            Err(e) => {
                // SAFETY: from `Box::into_raw` above; the failed load kept no borrow.
                drop(unsafe { Box::from_raw(storage) });
                return Err(Failure::Load(e));
            }
        };
        if let Some(k) = kernels
            && !model.use_kernels(k)
        {
            drop(model);
            // SAFETY: as above: the model that borrowed it is gone.
            drop(unsafe { Box::from_raw(storage) });
            return Err(Failure::Kernels(k));
        }
        let model: *mut Model<'static> = Box::into_raw(Box::new(model));
        // SAFETY: `model` is live until `Drop`, which drops the policy first.
        let policy = RtPolicy::new(unsafe { &*model }).with_replan_every(replan_every);
        Ok(Owned {
            policy: ManuallyDrop::new(policy),
            model,
            storage,
        })
    }

    fn model(&self) -> &Model<'static> {
        // SAFETY: live from `load` until `Drop`.
        unsafe { &*self.model }
    }
}

impl Drop for Owned {
    fn drop(&mut self) {
        // Borrowers first: the policy borrows the model, the model the storage.
        // SAFETY: each is dropped once, here, and never used afterwards.
        unsafe {
            ManuallyDrop::drop(&mut self.policy);
            drop(Box::from_raw(self.model));
            drop(Box::from_raw(self.storage));
        }
    }
}

/// Why a load failed.
enum Failure {
    Load(RtLoadError),
    Kernels(Kernels),
}

/// An f32 view of a Python array-like: a C-contiguous float32 array's own memory, or one copy
/// (numpy's conversion of another dtype or a list, or our copy of a strided array).
struct In<'py> {
    array: PyArrayLikeDyn<'py, f32, AllowTypeChange>,
    copy: Option<Vec<f32>>,
}

impl<'py> In<'py> {
    /// `obj` as an array of `ndim` dimensions (1: one vector, 2: one row per sample).
    fn new(name: &str, obj: &Bound<'py, PyAny>, ndim: usize) -> PyResult<In<'py>> {
        let array: PyArrayLikeDyn<'py, f32, AllowTypeChange> = obj.extract().map_err(|e| {
            PyTypeError::new_err(format!("{name}: expected an array of numbers, found {e}"))
        })?;
        if array.ndim() != ndim {
            let what = if ndim == 1 {
                "a 1-d array (one vector)"
            } else {
                "a 2-d array (one row per sample)"
            };
            return Err(PyValueError::new_err(format!(
                "{name}: expected {what}, found shape {:?}",
                array.shape()
            )));
        }
        // `as_slice` also accepts a Fortran-order array (numpy calls it contiguous too), whose
        // memory is not row by row: only C order is read in place.
        let copy = match array.is_c_contiguous() && array.as_slice().is_ok() {
            true => None,
            false => Some(array.as_array().iter().copied().collect()),
        };
        Ok(In { array, copy })
    }

    fn slice(&self) -> &[f32] {
        match &self.copy {
            Some(v) => v,
            // Checked C-contiguous in `new`.
            None => self.array.as_slice().unwrap_or_default(),
        }
    }

    fn rows(&self) -> usize {
        self.array.shape()[0]
    }
}

/// The output array: the caller's `out` (float32, C-contiguous, writeable, exactly `shape`) or a
/// new one.
fn output<'py>(
    py: Python<'py>,
    out: Option<&Bound<'py, PyAny>>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let Some(out) = out else {
        return Ok(PyArrayDyn::<f32>::zeros(py, IxDyn(shape), false));
    };
    let array = out.cast::<PyArrayDyn<f32>>().map_err(|_| {
        PyTypeError::new_err(format!(
            "out: expected a float32 numpy array, found {}",
            out.get_type()
        ))
    })?;
    if array.shape() != shape || !array.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "out: expected a C-contiguous float32 array of shape {shape:?}, found shape {:?}{}",
            array.shape(),
            if array.is_c_contiguous() {
                ""
            } else {
                " (not C-contiguous)"
            }
        )));
    }
    Ok(array.clone())
}

/// Writes into `out` with its memory borrowed mutably (after the inputs' shared borrows, so an
/// `out` that is also an input is refused by numpy's borrow check instead of aliased).
fn write_into<T>(
    out: &Bound<'_, PyArrayDyn<f32>>,
    f: impl FnOnce(&mut [f32]) -> PyResult<T>,
) -> PyResult<T> {
    let mut rw = out.try_readwrite().map_err(|e| {
        PyValueError::new_err(format!(
            "out: cannot write it ({e}; an input array cannot be the output)"
        ))
    })?;
    let slice = rw
        .as_slice_mut()
        .map_err(|e| PyValueError::new_err(format!("out: {e}")))?;
    f(slice)
}

fn same_rows(a: (&str, &In<'_>), b: (&str, &In<'_>)) -> PyResult<usize> {
    if a.1.rows() != b.1.rows() {
        return Err(PyValueError::new_err(format!(
            "{} and {}: expected the same number of rows, found {} and {}",
            a.0,
            b.0,
            a.1.rows(),
            b.1.rows()
        )));
    }
    Ok(a.1.rows())
}

/// One call's output: `out` (or a new array) of `n` values, written by `f`; on error `out` is
/// untouched.
fn single<'py>(
    py: Python<'py>,
    out: Option<&Bound<'py, PyAny>>,
    n: usize,
    f: impl FnOnce(&mut [f32]) -> Result<(), RtStepError>,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let out = output(py, out, &[n])?;
    write_into(&out, |dst| f(dst).map_err(|e| step_error(py, e, None)))?;
    Ok(out)
}

/// Runs `f(row of x, row of y, row of out)` for every row with the GIL released; the first
/// error stops it (rows before it are written) and names its row.
fn batch<F>(
    py: Python<'_>,
    x: &[f32],
    y: &[f32],
    rows: usize,
    out: &mut [f32],
    mut f: F,
) -> PyResult<()>
where
    F: FnMut(&[f32], &[f32], &mut [f32]) -> Result<(), RtStepError> + Send,
{
    let (xw, yw, ow) = (
        x.len() / rows.max(1),
        y.len() / rows.max(1),
        out.len() / rows.max(1),
    );
    let r = py.detach(|| {
        for r in 0..rows {
            let o = &mut out[r * ow..(r + 1) * ow];
            f(&x[r * xw..(r + 1) * xw], &y[r * yw..(r + 1) * yw], o).map_err(|e| (r, e))?;
        }
        Ok(())
    });
    r.map_err(|(row, e)| step_error(py, e, Some(row)))
}

/// A batched call over two row-aligned 2-d inputs named `a.0` and `b.0`: the output holds
/// `out_shape(rows)` and `f(policy, row of a, row of b, row of out)` runs for every row on one
/// fresh policy of `model`, with the GIL released.
fn pair_batch<'py, F>(
    py: Python<'py>,
    model: &Model<'_>,
    a: (&str, &Bound<'py, PyAny>),
    b: (&str, &Bound<'py, PyAny>),
    out: Option<&Bound<'py, PyAny>>,
    out_shape: &[usize],
    mut f: F,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>>
where
    F: FnMut(&mut RtPolicy<'_, '_>, &[f32], &[f32], &mut [f32]) -> Result<(), RtStepError> + Send,
{
    let (x, y) = (In::new(a.0, a.1, 2)?, In::new(b.0, b.1, 2)?);
    let rows = same_rows((a.0, &x), (b.0, &y))?;
    let mut shape = vec![rows];
    shape.extend_from_slice(out_shape);
    let out = output(py, out, &shape)?;
    let (xs, ys) = (x.slice(), y.slice());
    write_into(&out, |dst| {
        let mut p = RtPolicy::new(model);
        batch(py, xs, ys, rows, dst, |u, v, d| f(&mut p, u, v, d))
    })?;
    Ok(out)
}

/// A LAVL policy blob, loaded and validated, ready to step (`lavl.Policy.load(path)`).
#[pyclass(module = "lavl", name = "Policy")]
struct Policy {
    inner: Owned,
    blob_bytes: usize,
}

fn kernels_arg(s: &str) -> PyResult<Option<Kernels>> {
    if s == "best" {
        return Ok(None);
    }
    s.parse::<Kernels>()
        .map(Some)
        .map_err(|e| PyValueError::new_err(format!("kernels: {e}, found '{s}'")))
}

fn load(py: Python<'_>, blob: &[u8], kernels: &str, replan_every: u32) -> PyResult<Policy> {
    let k = kernels_arg(kernels)?;
    match Owned::load(blob, k, replan_every) {
        Ok(inner) => Ok(Policy {
            inner,
            blob_bytes: blob.len(),
        }),
        Err(Failure::Load(e)) => Err(load_error(py, e)),
        Err(Failure::Kernels(k)) => Err(PyValueError::new_err(format!(
            "kernels: this CPU cannot run the {} kernels",
            k.name()
        ))),
    }
}

/// The one dtype of every weight matrix, or `mixed`.
fn weight_dtype(model: &Model<'_>) -> &'static str {
    let mut all = model
        .header()
        .nets
        .iter()
        .flat_map(|n| n.layers.iter().map(|l| l.weight.dtype));
    let first: Option<DType> = all.next();
    match first {
        Some(d) if all.all(|e| e == d) => d.name(),
        Some(_) => "mixed",
        None => "none",
    }
}

#[pymethods]
impl Policy {
    /// Loads a blob file (`lavl-export` output). `kernels`: `best` (what `Model::from_bytes`
    /// picks on this CPU), `generic`, `avx512`, `avxvnni`, `avx2`, `neondot` or `neon`. `replan_every`: plan a subgoal
    /// every k `step` calls (1, the reference behaviour, re-plans every step).
    #[staticmethod]
    #[pyo3(signature = (path, *, kernels = "best", replan_every = 1))]
    fn load(py: Python<'_>, path: PathBuf, kernels: &str, replan_every: u32) -> PyResult<Policy> {
        let blob = std::fs::read(&path)?;
        load(py, &blob, kernels, replan_every)
    }

    /// Loads a blob from `bytes` (or any bytes-like object); the weights are copied, so the
    /// buffer may be freed afterwards.
    #[staticmethod]
    #[pyo3(signature = (data, *, kernels = "best", replan_every = 1))]
    fn from_bytes(
        py: Python<'_>,
        data: &Bound<'_, PyAny>,
        kernels: &str,
        replan_every: u32,
    ) -> PyResult<Policy> {
        if let Ok(b) = data.cast::<PyBytes>() {
            return load(py, b.as_bytes(), kernels, replan_every);
        }
        // pyo3's buffer API needs the limited API of 3.11; memoryview reads any bytes-like
        // object (bytearray, memoryview, an array's buffer) on every version.
        let bytes = py
            .import("builtins")?
            .getattr("memoryview")?
            .call1((data,))
            .and_then(|view| view.call_method0("tobytes"))
            .map_err(|_| {
                PyTypeError::new_err(format!(
                    "data: expected bytes or a bytes-like object, found {}",
                    data.get_type()
                ))
            })?;
        let bytes = bytes.cast::<PyBytes>()?.as_bytes();
        load(py, bytes, kernels, replan_every)
    }

    /// Dimensions: `obs_dim`, `goal_dim`, `action_dim`, `subgoal_dim` (0 for a flat policy
    /// without `rep`), `latent_dim` (0 without value networks).
    #[getter]
    fn dims<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let h = self.inner.model().header();
        let d = PyDict::new(py);
        d.set_item("obs_dim", h.obs_dim)?;
        d.set_item("goal_dim", h.goal_dim)?;
        d.set_item("action_dim", h.action_dim)?;
        d.set_item("subgoal_dim", h.subgoal_dim)?;
        d.set_item("latent_dim", h.latent_dim)?;
        Ok(d)
    }

    /// What the blob says about itself: env id, kind, provenance, weight dtype, networks, action
    /// bounds, CRC, and the kernels this policy runs on.
    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.inner.model();
        let h = m.header();
        let meta = m.meta();
        let d = PyDict::new(py);
        d.set_item("env_id", h.env_id.as_str())?;
        d.set_item(
            "kind",
            match m.kind() {
                PolicyKind::Hierarchical => "hierarchical",
                PolicyKind::Flat => "flat",
            },
        )?;
        d.set_item("has_value", meta.has_value)?;
        d.set_item("dtype", weight_dtype(m))?;
        d.set_item("agent", h.provenance.agent.as_str())?;
        d.set_item("dataset", h.provenance.dataset.as_str())?;
        d.set_item("train_steps", h.provenance.train_steps)?;
        d.set_item("trainer_revision", h.provenance.trainer_revision.as_str())?;
        d.set_item("subgoal_steps", h.subgoal_steps)?;
        d.set_item("discount", h.discount)?;
        d.set_item("action_low", h.action_low.as_slice())?;
        d.set_item("action_high", h.action_high.as_slice())?;
        d.set_item("crc", m.crc())?;
        d.set_item("blob_bytes", self.blob_bytes)?;
        d.set_item("kernels", m.kernels().name())?;
        let nets = PyDict::new(py);
        for spec in h.nets.iter() {
            let n = PyDict::new(py);
            n.set_item("input_dim", spec.input_dim)?;
            let widths: Vec<u16> = spec.layers.iter().map(|l| l.out_dim).collect();
            n.set_item("widths", widths)?;
            let dtypes: Vec<&str> = spec.layers.iter().map(|l| l.weight.dtype.name()).collect();
            n.set_item("dtypes", PyList::new(py, dtypes)?)?;
            n.set_item(
                "layer_norm",
                spec.layers.iter().any(|l| l.layer_norm.is_some()),
            )?;
            nets.set_item(spec.net.prefix(), n)?;
        }
        d.set_item("networks", nets)?;
        Ok(d)
    }

    /// The kernel set this policy runs on: `generic`, `avx512`, `avxvnni`, `avx2`, `neondot` or `neon`.
    #[getter]
    fn kernels(&self) -> &'static str {
        self.inner.model().kernels().name()
    }

    /// Forgets the current subgoal: the next `step` plans afresh. Call at episode start.
    fn reset(&mut self) {
        self.inner.policy.reset();
    }

    /// The subgoal the last `step` or `subgoal` call planned (a copy).
    #[getter]
    fn current_subgoal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArrayDyn<f32>> {
        let s = self.inner.policy.current_subgoal();
        let a = PyArrayDyn::<f32>::zeros(py, IxDyn(&[s.len()]), false);
        // A fresh array nobody else holds: the borrow cannot fail.
        if let Ok(mut rw) = a.try_readwrite()
            && let Ok(dst) = rw.as_slice_mut()
        {
            dst.copy_from_slice(s);
        }
        a
    }

    /// One control step: the action (`action_dim`) for `(obs, goal)`, re-planning the subgoal
    /// per `replan_every`. On error `out` is untouched.
    #[pyo3(signature = (obs, goal, out = None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (o, g) = (In::new("obs", obs, 1)?, In::new("goal", goal, 1)?);
        let n = self.inner.model().header().action_dim as usize;
        let policy = &mut self.inner.policy;
        single(py, out, n, |dst| policy.step(o.slice(), g.slice(), dst))
    }

    /// The high-level policy's subgoal (`subgoal_dim`, length `sqrt(subgoal_dim)`) for
    /// `(obs, goal)`.
    #[pyo3(signature = (obs, goal, out = None))]
    fn subgoal<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (o, g) = (In::new("obs", obs, 1)?, In::new("goal", goal, 1)?);
        let n = self.inner.model().header().subgoal_dim as usize;
        let policy = &mut self.inner.policy;
        single(py, out, n, |dst| policy.subgoal(o.slice(), g.slice(), dst))
    }

    /// The low-level policy's action (`action_dim`, clipped to the blob's bounds) towards
    /// `subgoal` (in phi-space, as `subgoal` and `encode_goal` return it).
    #[pyo3(signature = (obs, subgoal, out = None))]
    fn action<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        subgoal: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (o, s) = (In::new("obs", obs, 1)?, In::new("subgoal", subgoal, 1)?);
        let n = self.inner.model().header().action_dim as usize;
        let policy = &mut self.inner.policy;
        single(py, out, n, |dst| policy.action(o.slice(), s.slice(), dst))
    }

    /// The LAN value `V(s, g)` (minus a steps-to-goal estimate); `StepError` when the blob has
    /// no value networks.
    fn value(
        &mut self,
        py: Python<'_>,
        obs: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
    ) -> PyResult<f32> {
        let (o, g) = (In::new("obs", obs, 1)?, In::new("goal", goal, 1)?);
        self.inner
            .policy
            .value(o.slice(), g.slice())
            .map_err(|e| step_error(py, e, None))
    }

    /// phi(goal) (`subgoal_dim`, length-normalised): a goal in the space `action` takes.
    #[pyo3(signature = (goal, out = None))]
    fn encode_goal<'py>(
        &mut self,
        py: Python<'py>,
        goal: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let g = In::new("goal", goal, 1)?;
        let n = self.inner.model().header().subgoal_dim as usize;
        let policy = &mut self.inner.policy;
        single(py, out, n, |dst| policy.encode_goal(g.slice(), dst))
    }

    /// `step` for every row of `obs` (N x obs_dim) and `goals` (N x goal_dim): N x action_dim.
    /// Rows are independent states, so every row plans its own subgoal (the reference
    /// behaviour; this policy's `replan_every` schedule is neither used nor advanced).
    #[pyo3(signature = (obs, goals, out = None))]
    fn step_batch<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        goals: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let model = self.inner.model();
        pair_batch(
            py,
            model,
            ("obs", obs),
            ("goals", goals),
            out,
            &[model.header().action_dim as usize],
            |p, a, b, d| p.step(a, b, d),
        )
    }

    /// `subgoal` for every row: N x subgoal_dim.
    #[pyo3(signature = (obs, goals, out = None))]
    fn subgoal_batch<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        goals: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let model = self.inner.model();
        pair_batch(
            py,
            model,
            ("obs", obs),
            ("goals", goals),
            out,
            &[model.header().subgoal_dim as usize],
            |p, a, b, d| p.subgoal(a, b, d),
        )
    }

    /// `action` for every row of `obs` and `subgoals` (N x subgoal_dim): N x action_dim.
    #[pyo3(signature = (obs, subgoals, out = None))]
    fn action_batch<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        subgoals: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let model = self.inner.model();
        pair_batch(
            py,
            model,
            ("obs", obs),
            ("subgoals", subgoals),
            out,
            &[model.header().action_dim as usize],
            |p, a, b, d| p.action(a, b, d),
        )
    }

    /// `value` for every row: N values.
    #[pyo3(signature = (obs, goals, out = None))]
    fn value_batch<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        goals: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let model = self.inner.model();
        pair_batch(
            py,
            model,
            ("obs", obs),
            ("goals", goals),
            out,
            &[],
            |p, a, b, d| {
                d[0] = p.value(a, b)?;
                Ok(())
            },
        )
    }

    /// `encode_goal` for every row of `goals`: N x subgoal_dim.
    #[pyo3(signature = (goals, out = None))]
    fn encode_goal_batch<'py>(
        &self,
        py: Python<'py>,
        goals: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let g = In::new("goals", goals, 2)?;
        let rows = g.rows();
        let model = self.inner.model();
        let out = output(py, out, &[rows, model.header().subgoal_dim as usize])?;
        let y = g.slice();
        write_into(&out, |dst| {
            let mut p = RtPolicy::new(model);
            batch(py, y, y, rows, dst, |_, b, d| p.encode_goal(b, d))
        })?;
        Ok(out)
    }

    fn __repr__(&self) -> String {
        let m = self.inner.model();
        let h = m.header();
        format!(
            "<lavl.Policy {} {} {}{}, obs {} goal {} action {} subgoal {}, {} kernels>",
            h.env_id.as_str(),
            match m.kind() {
                PolicyKind::Hierarchical => "hierarchical",
                PolicyKind::Flat => "flat",
            },
            weight_dtype(m),
            if m.meta().has_value {
                " with value"
            } else {
                ""
            },
            h.obs_dim,
            h.goal_dim,
            h.action_dim,
            h.subgoal_dim,
            m.kernels().name()
        )
    }
}

#[pymodule]
fn _lavl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<Policy>()?;
    m.add("LoadError", py.get_type::<LoadError>())?;
    m.add("StepError", py.get_type::<StepError>())?;
    m.add("FORMAT_VERSION", lavl_runtime::blob::VERSION)?;
    Ok(())
}
