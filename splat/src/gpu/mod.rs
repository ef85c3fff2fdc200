//! The wgpu rasterizer backend (cargo feature `wgpu`): the CPU rasterizer's algorithm as WGSL
//! compute kernels, behind [`crate::Rasterizer`].
//!
//! One forward is five dispatches over buffers that stay on the device until the backward:
//!
//! 1. `project` (per Gaussian): EWA projection, packed features, per-tile splat counts;
//! 2. `scan` (one workgroup): tile offsets; the total is read back to size the pair buffer;
//! 3. `emit` (per Gaussian): (depth bits, index) pairs into each covered tile's segment;
//! 4. `sort_tiles` (per tile): a bitonic sort of the segment, front to back;
//! 5. `forward_tile` (full images: per tile, the splats loaded into workgroup memory in
//!    batches) or `forward` (sparse lists: per pixel): front-to-back compositing of every
//!    requested channel;
//!
//! and the backward two more: `backward_pixels` (per pixel, back to front, adding to
//! per-Gaussian gradient rows; full images `backward_tile`) and `backward_gaussians` (per
//! Gaussian, projection backward).
//!
//! The compositing kernels (5 and the first of the backward) handle the packed features in
//! slices of at most [`SLICE_FEATURES`] values, one dispatch each, so that CLIP-width latents
//! are composited on the device too; the slices' shares of the geometry gradient add up (d
//! loss / d alpha is a sum over the features). The backward's float adds are native f32
//! atomics where the adapter has them (`SHADER_FLOAT32_ATOMIC`), else compare-and-swap loops.
//!
//! Software adapters: Mesa's llvmpipe ends every loop of a shader invocation once 65,535 loop
//! iterations (of all its loops together) have run, without an error, so a long enough
//! compositing walk comes out wrong there. The compositing kernels count an upper bound of
//! their loop iterations and raise a status flag past [`LOOP_BUDGET`]; on a software adapter
//! the backend then renders (or differentiates) that call on the CPU rasterizer instead
//! ([`GpuState::on_device`] says which). Hardware adapters have no such bound.
//!
//! Conventions are the CPU backend's: the same culling, Jacobian clamp, low-pass, alpha clamp
//! (0.99), skip below 1/255, exclusive early stop at transmittance 1e-4, depth-then-index order.
//! Results agree with the CPU to float rounding, not bit for bit: GPU `exp`, `log` and division
//! are not correctly rounded, the compiler may fuse multiply-adds, and the backward's per-Gaussian
//! sums are float atomics (compare-and-swap loops) whose order depends on scheduling, so the
//! backward is not bit-reproducible from run to run either.
//!
//! Device failures: a lost device (the driver's callback, or a poll that fails), an
//! out-of-memory error and an error the driver reports outside a call are errors of the call
//! ([`SplatError::Gpu`]), never panics. After a loss the device is out of use: every later
//! call fails at once with the loss's reason ([`GpuContext::failure`]). With
//! [`crate::DeviceFailure::Cpu`] ([`WgpuRasterizer::on_failure`]) a failed call is redone on
//! the CPU rasterizer instead and the device is given up for the rest of the run. [`FAULT_ENV`]
//! injects such a failure, for tests of that path.
//!
//! Through [`crate::Rasterizer`] the field is uploaded at every forward and the gradients come
//! back to the host, where the optimiser (Adam) runs, as with the CPU backend. A training loop
//! that wants neither uses [`DeviceTraining`] (via [`crate::Backend::resident_training`]): the
//! packed field, its gradient and the Adam moments stay on the device across iterations, one
//! more kernel (`adam`, adam.wgsl) steps it, and only the rendered images (for the host's
//! losses), the image gradients and, at the end, the trained field cross the bus.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use crate::camera::Camera;
use crate::channels::{ChannelSet, FeatureLayout, RenderOutput};
use crate::error::SplatError;
use crate::field::{FieldGrad, GaussianField, Param};
use crate::project::{CamPre, TILE_SIZE};
use crate::raster::{self, CheckMode, ForwardState, Pixels, RasterConfig};

mod resident;
pub use resident::DeviceTraining;

/// The environment variable that names a wgpu adapter (a case-insensitive substring of its
/// name, e.g. `llvmpipe` for Mesa's software Vulkan); without it only hardware adapters are
/// taken.
pub const ADAPTER_ENV: &str = "GGBENCH_WGPU_ADAPTER";

/// The environment variable that injects a device failure ([`Fault`]) into the backend a
/// `bench` run opens: `lose-after:N` or `oom-after:N`. For tests of the failure path.
pub const FAULT_ENV: &str = "GGBENCH_WGPU_FAULT";

/// A device failure injected at the device's N-th queue submission (counted from 1 over the
/// context's life), for tests of the failure path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// Destroys the device (`wgpu::Device::destroy`): a real loss, every later use fails.
    LoseAfter(usize),
    /// Fails that one submission as out of device memory; the device stays usable.
    OomAfter(usize),
}

impl Fault {
    /// Parses `lose-after:N` or `oom-after:N` (N >= 1).
    pub fn parse(text: &str) -> Result<Self, SplatError> {
        let bad = || {
            gpu_error(format!(
                "{FAULT_ENV}={text:?} is not a fault: expected lose-after:N or oom-after:N \
                 with N >= 1"
            ))
        };
        let (kind, count) = text.trim().split_once(':').ok_or_else(bad)?;
        let count: usize = count.trim().parse().map_err(|_| bad())?;
        if count == 0 {
            return Err(bad());
        }
        match kind.trim() {
            "lose-after" => Ok(Self::LoseAfter(count)),
            "oom-after" => Ok(Self::OomAfter(count)),
            _ => Err(bad()),
        }
    }

    /// [`FAULT_ENV`] when set and non-empty.
    pub fn from_env() -> Result<Option<Self>, SplatError> {
        match std::env::var(FAULT_ENV) {
            Ok(text) if !text.trim().is_empty() => Self::parse(&text).map(Some),
            _ => Ok(None),
        }
    }
}

const COMMON: &str = include_str!("common.wgsl");
/// The backward's float adds with native f32 atomics, and with compare-and-swap loops.
const ATOMICS_NATIVE: &str = include_str!("atomics_native.wgsl");
const ATOMICS_CAS: &str = include_str!("atomics_cas.wgsl");
/// Where an atomics file splits into its global part and its workgroup part.
const SHARED_MARK: &str = "// @shared";
/// The Adam step of device-resident training ([`DeviceTraining`]).
const ADAM: &str = include_str!("adam.wgsl");
/// The field binding and projection terms `project` and `backward_gaussians` share.
const GEOMETRY: &str = include_str!("geometry.wgsl");
/// Each kernel: entry point, whether it takes [`GEOMETRY`], source.
const KERNELS: [(&str, bool, &str); 9] = [
    ("project", true, include_str!("project.wgsl")),
    ("scan", false, include_str!("scan.wgsl")),
    ("emit", false, include_str!("emit.wgsl")),
    ("sort_tiles", false, include_str!("sort.wgsl")),
    ("forward", false, include_str!("forward.wgsl")),
    ("forward_tile", false, include_str!("forward_tile.wgsl")),
    (
        "backward_pixels",
        false,
        include_str!("backward_pixels.wgsl"),
    ),
    ("backward_tile", false, include_str!("backward_tile.wgsl")),
    (
        "backward_gaussians",
        true,
        include_str!("backward_gaussians.wgsl"),
    ),
];
/// Invocations per workgroup of every kernel.
const WORKGROUP: u32 = 256;
/// Largest workgroup count along one dispatch dimension (WebGPU's guaranteed limit).
const MAX_GROUPS: u32 = 65_535;
/// Floats per Gaussian in the projected buffer (`PROJ` in common.wgsl).
const PROJ: usize = 10;
/// Leading entries of a per-Gaussian gradient row (`GEOM` in common.wgsl).
const GEOM: usize = 6;

/// The widest slice of the packed features (`[rgb 3 | depth 1 | normal 3 | latent D]`) one
/// compositing dispatch handles: 135, every channel with latents up to 128-d in one pass; the
/// CLIP-width latents of `ours-no-distill-module` and `ours-no-efd` (519 values) take four.
pub const SLICE_FEATURES: usize = 135;

/// The loop iterations per invocation past which a compositing kernel raises its status flag
/// (`LOOP_BUDGET` in common.wgsl), under llvmpipe's 65,535.
pub const LOOP_BUDGET: u32 = 60_000;

/// The slices `(first value, width)` of a packed feature vector of `dim` values (one empty
/// slice when `dim` is 0: the pass still composites alpha).
fn slices(dim: usize) -> Vec<(usize, usize)> {
    if dim == 0 {
        return vec![(0, 0)];
    }
    (0..dim)
        .step_by(SLICE_FEATURES)
        .map(|off| (off, SLICE_FEATURES.min(dim - off)))
        .collect()
}

/// Which adapter to open.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum AdapterRequest {
    /// The first hardware adapter (discrete before integrated before virtual); software
    /// adapters are never taken.
    Hardware,
    /// The first adapter, hardware or software, whose name contains this (case-insensitive).
    Named(String),
}

impl AdapterRequest {
    /// [`ADAPTER_ENV`] when set and non-empty, else [`AdapterRequest::Hardware`].
    pub fn from_env() -> Self {
        match std::env::var(ADAPTER_ENV) {
            Ok(name) if !name.trim().is_empty() => Self::Named(name.trim().to_owned()),
            _ => Self::Hardware,
        }
    }
}

/// The pipelines of one packed feature length.
struct Kernels {
    pipelines: HashMap<&'static str, wgpu::ComputePipeline>,
}

impl Kernels {
    fn get(&self, name: &str) -> &wgpu::ComputePipeline {
        &self.pipelines[name]
    }
}

/// An open device: adapter, queue and the compiled kernels (per feature length).
pub struct GpuContext {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    /// Whether the device has native f32 atomics (`SHADER_FLOAT32_ATOMIC`).
    float_atomics: bool,
    /// Forwards and backwards redone on the CPU for a software adapter's loop bound.
    cpu_forwards: AtomicUsize,
    cpu_backwards: AtomicUsize,
    kernels: Mutex<HashMap<usize, Arc<Kernels>>>,
    /// The `adam` kernel of device-resident training, compiled on first use.
    adam: Mutex<Option<wgpu::ComputePipeline>>,
    /// Why the device is out of use (lost, or given up under [`crate::DeviceFailure::Cpu`]);
    /// shared with the device-lost and uncaptured-error callbacks.
    failure: Arc<Mutex<Option<String>>>,
    /// Calls redone on the CPU because the device had failed (forwards, backwards).
    failover_forwards: AtomicUsize,
    failover_backwards: AtomicUsize,
    /// Queue submissions so far, and the injected fault.
    submissions: AtomicUsize,
    fault: Option<Fault>,
}

/// Records `reason` as why the device is out of use, unless one is recorded already.
fn record_failure(slot: &Mutex<Option<String>>, reason: String) {
    let mut slot = slot
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if slot.is_none() {
        *slot = Some(reason);
    }
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext")
            .field("adapter", &self.adapter_name())
            .finish()
    }
}

fn gpu_error(problem: impl Into<String>) -> SplatError {
    SplatError::Gpu {
        problem: problem.into(),
    }
}

fn describe(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

impl GpuContext {
    /// Opens the adapter `request` names. Fails with the list of adapters tried when none
    /// fits.
    pub fn open(request: &AdapterRequest) -> Result<Self, SplatError> {
        Self::open_with_fault(request, None)
    }

    /// [`Self::open`] with `fault` injected (tests of the failure path).
    pub fn open_with_fault(
        request: &AdapterRequest,
        fault: Option<Fault>,
    ) -> Result<Self, SplatError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::PRIMARY));
        let tried: Vec<String> = adapters.iter().map(|a| describe(&a.get_info())).collect();
        let tried_text = if tried.is_empty() {
            "no adapter at all (no Vulkan, Metal or DX12 driver answered)".to_owned()
        } else {
            tried.join(", ")
        };
        let rank = |t: wgpu::DeviceType| match t {
            wgpu::DeviceType::DiscreteGpu => Some(0),
            wgpu::DeviceType::IntegratedGpu => Some(1),
            wgpu::DeviceType::VirtualGpu => Some(2),
            _ => None,
        };
        let chosen = match request {
            AdapterRequest::Hardware => adapters
                .into_iter()
                .filter_map(|a| rank(a.get_info().device_type).map(|r| (r, a)))
                .min_by_key(|(r, _)| *r)
                .map(|(_, a)| a)
                .ok_or_else(|| {
                    gpu_error(format!(
                        "no hardware GPU adapter found; tried: {tried_text}. A software adapter \
                         is used only by name: set {ADAPTER_ENV}=llvmpipe (Mesa lavapipe), or \
                         use --backend cpu"
                    ))
                })?,
            AdapterRequest::Named(name) => {
                let want = name.to_lowercase();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&want))
                    .ok_or_else(|| {
                        gpu_error(format!(
                            "no wgpu adapter named like {name:?} ({ADAPTER_ENV}); tried: \
                             {tried_text}"
                        ))
                    })?
            }
        };
        let info = chosen.get_info();
        let float_atomics = chosen
            .features()
            .contains(wgpu::Features::SHADER_FLOAT32_ATOMIC);
        let required_features = if float_atomics {
            wgpu::Features::SHADER_FLOAT32_ATOMIC
        } else {
            wgpu::Features::empty()
        };
        let (device, queue) = pollster::block_on(chosen.request_device(&wgpu::DeviceDescriptor {
            label: Some("ggbench splat"),
            required_features,
            required_limits: chosen.limits(),
            ..Default::default()
        }))
        .map_err(|e| gpu_error(format!("opening {}: {e}", describe(&info))))?;
        let failure = Arc::new(Mutex::new(None));
        let lost = failure.clone();
        device.set_device_lost_callback(move |reason, message| {
            let mut text = format!("device lost ({reason:?})");
            if !message.trim().is_empty() {
                text += &format!(": {}", message.trim());
            }
            if let (wgpu::DeviceLostReason::Destroyed, Some(Fault::LoseAfter(n))) = (reason, fault)
            {
                text += &format!(", destroyed by {FAULT_ENV}=lose-after:{n}");
            }
            record_failure(&lost, text);
        });
        // wgpu's default handler panics; an error outside our scopes puts the device out of use.
        let uncaptured = failure.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            record_failure(
                &uncaptured,
                format!(
                    "device error outside a call: {}",
                    e.to_string().replace('\n', " ")
                ),
            );
        }));
        Ok(Self {
            device,
            queue,
            info,
            float_atomics,
            cpu_forwards: AtomicUsize::new(0),
            cpu_backwards: AtomicUsize::new(0),
            kernels: Mutex::new(HashMap::new()),
            adam: Mutex::new(None),
            failure,
            failover_forwards: AtomicUsize::new(0),
            failover_backwards: AtomicUsize::new(0),
            submissions: AtomicUsize::new(0),
            fault,
        })
    }

    /// Why the device is out of use: lost (its reason), or given up after an error under
    /// [`crate::DeviceFailure::Cpu`]; `None` while it is usable.
    pub fn failure(&self) -> Option<String> {
        self.failure
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// Puts the device out of use for `reason` (kept if one is recorded already).
    pub(crate) fn give_up(&self, reason: String) {
        record_failure(&self.failure, reason);
    }

    /// How many forwards and backwards were redone on the CPU because the device had failed.
    pub fn failovers(&self) -> (usize, usize) {
        (
            self.failover_forwards.load(Ordering::Relaxed),
            self.failover_backwards.load(Ordering::Relaxed),
        )
    }

    /// `Ok` while the device is usable, else the error every call then fails with.
    fn usable(&self) -> Result<(), SplatError> {
        match self.failure() {
            None => Ok(()),
            Some(reason) => Err(gpu_error(format!(
                "the device {} is out of use: {reason}",
                self.adapter_name()
            ))),
        }
    }

    /// Submits `commands` to the queue, once the device is known usable; the injected
    /// [`Fault`] strikes here.
    fn submit(&self, commands: wgpu::CommandBuffer) -> Result<(), SplatError> {
        self.usable()?;
        let count = self.submissions.fetch_add(1, Ordering::Relaxed) + 1;
        match self.fault {
            // The loss comes while the work is in flight, as a real one would: wgpu's callback
            // and the wait that follows report it.
            Some(Fault::LoseAfter(n)) if n == count => {
                self.queue.submit([commands]);
                self.device.destroy();
                return Ok(());
            }
            Some(Fault::OomAfter(n)) if n == count => {
                return Err(gpu_error(format!(
                    "out of device memory (injected by {FAULT_ENV}=oom-after:{n} at \
                     submission {n})"
                )));
            }
            _ => {}
        }
        self.queue.submit([commands]);
        Ok(())
    }

    /// The adapter, as `name (backend, device type)`.
    pub fn adapter_name(&self) -> String {
        describe(&self.info)
    }

    /// Whether the adapter is a software one (such as lavapipe).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// How many forwards and backwards of this device were run on the CPU rasterizer instead,
    /// because a software adapter's loop bound would have cut them short (module docs).
    pub fn cpu_fallbacks(&self) -> (usize, usize) {
        (
            self.cpu_forwards.load(Ordering::Relaxed),
            self.cpu_backwards.load(Ordering::Relaxed),
        )
    }

    /// Whether the backward's float adds are native f32 atomics (else compare-and-swap loops).
    pub fn has_float_atomics(&self) -> bool {
        self.float_atomics
    }

    /// Whether the backward kernels' loop bound can be trusted: on a software adapter only
    /// with native float atomics (the retries of compare-and-swap adds are not counted, and
    /// under contention they alone pass llvmpipe's bound). Otherwise the backward runs on the
    /// CPU rasterizer.
    pub fn backward_on_device(&self) -> bool {
        !self.is_software() || self.float_atomics
    }

    fn kernels(&self, dim: usize) -> Result<Arc<Kernels>, SplatError> {
        let mut cache = self
            .kernels
            .lock()
            .map_err(|_| gpu_error("kernel cache poisoned by an earlier panic"))?;
        if let Some(k) = cache.get(&dim) {
            return Ok(k.clone());
        }
        let slice = dim.min(SLICE_FEATURES);
        let common = COMMON
            .replace("FEATURE_DIMu", &format!("{dim}u"))
            .replace("SLICE_MAXu", &format!("{slice}u"))
            .replace("SLICE_ARRAYu", &format!("{}u", slice.max(1)))
            .replace("LOOP_BUDGETu", &format!("{LOOP_BUDGET}u"));
        let (atomics, scalar) = if self.float_atomics {
            (ATOMICS_NATIVE, "f32")
        } else {
            (ATOMICS_CAS, "u32")
        };
        let (global_adds, shared_adds) = atomics
            .split_once(SHARED_MARK)
            .ok_or_else(|| gpu_error("the atomics kernel source lacks its @shared part"))?;
        let pipelines = self.guarded("compiling the kernels", || {
            let mut pipelines = HashMap::new();
            for (entry, geometry, source) in KERNELS {
                let geometry = if geometry { GEOMETRY } else { "" };
                let source = source
                    .replace("ATOMIC_SCALAR", scalar)
                    .replace("ADD_GLOBAL", global_adds)
                    .replace("ADD_SHARED", shared_adds);
                let module = self
                    .device
                    .create_shader_module(wgpu::ShaderModuleDescriptor {
                        label: Some(entry),
                        source: wgpu::ShaderSource::Wgsl(
                            format!("{common}\n{geometry}\n{source}").into(),
                        ),
                    });
                let pipeline =
                    self.device
                        .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                            label: Some(entry),
                            layout: None,
                            module: &module,
                            entry_point: Some(entry),
                            compilation_options: Default::default(),
                            cache: None,
                        });
                pipelines.insert(entry, pipeline);
            }
            Ok(pipelines)
        })?;
        // Cached only once compiled without an error.
        let kernels = Arc::new(Kernels { pipelines });
        cache.insert(dim, kernels.clone());
        Ok(kernels)
    }

    /// The `adam` kernel (adam.wgsl), compiled once per device.
    fn adam_pipeline(&self) -> Result<wgpu::ComputePipeline, SplatError> {
        let mut slot = self
            .adam
            .lock()
            .map_err(|_| gpu_error("kernel cache poisoned by an earlier panic"))?;
        if let Some(p) = &*slot {
            return Ok(p.clone());
        }
        let pipeline = self.guarded("compiling the adam kernel", || {
            let module = self
                .device
                .create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some("adam"),
                    source: wgpu::ShaderSource::Wgsl(ADAM.into()),
                });
            let pipeline = self
                .device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some("adam"),
                    layout: None,
                    module: &module,
                    entry_point: Some("adam"),
                    compilation_options: Default::default(),
                    cache: None,
                });
            Ok(pipeline)
        })?;
        *slot = Some(pipeline.clone());
        Ok(pipeline)
    }

    fn storage(&self, label: &str, bytes: &[u8]) -> wgpu::Buffer {
        self.buffer_with(
            label,
            bytes,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        )
    }

    /// A buffer of `usage` holding `bytes` (zero-padded to at least 16 bytes, a multiple of
    /// 4), written through the queue: wgpu panics on a buffer mapped at creation once the
    /// device is lost, while a queued write reports an error.
    fn buffer_with(&self, label: &str, bytes: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        let size = bytes.len().max(16).next_multiple_of(4);
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size as u64,
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        if bytes.len().is_multiple_of(4) {
            self.queue.write_buffer(&buffer, 0, bytes);
        } else {
            let mut padded = bytes.to_vec();
            padded.resize(bytes.len().next_multiple_of(4), 0);
            self.queue.write_buffer(&buffer, 0, &padded);
        }
        buffer
    }

    fn zeroed(&self, label: &str, bytes: usize) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.max(16).next_multiple_of(4) as u64,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// Records one dispatch of kernel `entry` over `groups` workgroups, with `buffers` bound
    /// in order at bindings 0, 1, ...
    fn dispatch(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        kernels: &Kernels,
        entry: &str,
        buffers: &[&wgpu::Buffer],
        groups: u32,
    ) {
        self.dispatch_pipeline(encoder, kernels.get(entry), entry, buffers, groups);
    }

    /// [`Self::dispatch`] of a pipeline outside the per-feature-length kernel sets.
    fn dispatch_pipeline(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        pipeline: &wgpu::ComputePipeline,
        entry: &str,
        buffers: &[&wgpu::Buffer],
        groups: u32,
    ) {
        let entries: Vec<wgpu::BindGroupEntry<'_>> = buffers
            .iter()
            .enumerate()
            .map(|(binding, b)| wgpu::BindGroupEntry {
                binding: binding as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        let bind = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(entry),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(entry),
            timestamp_writes: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &bind, &[]);
        if groups == 0 {
            return;
        }
        // Folded into two dimensions past 65,535 (the kernels read the group as x + 65535 y).
        if groups <= MAX_GROUPS {
            pass.dispatch_workgroups(groups, 1, 1);
        } else {
            pass.dispatch_workgroups(MAX_GROUPS, groups.div_ceil(MAX_GROUPS), 1);
        }
    }

    /// Copies `len` bytes of each `(buffer, len)` into mappable buffers, submits `encoder`,
    /// waits and returns the bytes.
    fn submit_and_read(
        &self,
        mut encoder: wgpu::CommandEncoder,
        reads: &[(&wgpu::Buffer, usize)],
    ) -> Result<Vec<Vec<u8>>, SplatError> {
        let staging: Vec<(wgpu::Buffer, usize)> = reads
            .iter()
            .map(|&(src, len)| {
                let size = len.max(4).next_multiple_of(4) as u64;
                let dst = self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("readback"),
                    size,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                encoder.copy_buffer_to_buffer(src, 0, &dst, 0, size);
                (dst, len)
            })
            .collect();
        self.submit(encoder.finish())?;
        let (sender, mapped) = std::sync::mpsc::channel();
        for (buffer, _) in &staging {
            let sender = sender.clone();
            buffer.map_async(wgpu::MapMode::Read, .., move |r| {
                let _ = sender.send(r);
            });
        }
        drop(sender);
        if let Err(e) = self.device.poll(wgpu::PollType::wait_indefinitely()) {
            // A poll fails when the device is lost: out of use from now on.
            self.give_up(format!("waiting for the device failed: {e}"));
            return Err(gpu_error(format!("waiting for the device: {e}")));
        }
        // A loss during the wait (reported by the callback) fails the reads.
        self.usable()?;
        for r in mapped.try_iter() {
            r.map_err(|e| gpu_error(format!("mapping a result for reading: {e}")))?;
        }
        staging
            .iter()
            .map(|(buffer, len)| {
                let view = buffer
                    .get_mapped_range(..)
                    .map_err(|e| gpu_error(format!("reading a result back: {e}")))?;
                let bytes = view[..*len].to_vec();
                drop(view);
                buffer.unmap();
                Ok(bytes)
            })
            .collect()
    }

    /// Runs `work` inside validation, internal and out-of-memory error scopes, so that a
    /// failure is an error of the call (naming `what`), not a panic nor a mark on the device.
    fn guarded<T>(
        &self,
        what: &str,
        work: impl FnOnce() -> Result<T, SplatError>,
    ) -> Result<T, SplatError> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let internal = self.device.push_error_scope(wgpu::ErrorFilter::Internal);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = work();
        let validation = pollster::block_on(validation.pop());
        let internal = pollster::block_on(internal.pop());
        let oom = pollster::block_on(oom.pop());
        // A loss during the work explains whatever else went wrong.
        self.usable().map_err(|e| match e {
            SplatError::Gpu { problem } => gpu_error(format!("{what}: {problem}")),
            e => e,
        })?;
        if let Some(e) = oom {
            return Err(gpu_error(format!("{what}: out of device memory: {e}")));
        }
        if let Some(e) = validation.or(internal) {
            return Err(gpu_error(format!("{what}: {e}")));
        }
        result
    }

    /// A packed field of `shape` in `buffer`, read back to the host.
    fn read_field(
        &self,
        buffer: &wgpu::Buffer,
        shape: FieldShape,
    ) -> Result<GaussianField, SplatError> {
        let values = self.guarded("reading a device field back", || {
            let encoder = self
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("field readback"),
                });
            let read = self.submit_and_read(encoder, &[(buffer, shape.packed_len() * 4)])?;
            Ok(floats(&read[0]))
        })?;
        unpack_field(&values, shape)
    }
}

/// The sizes of a field, all a render needs of it besides its values, and the packed layout
/// the kernels read: the arrays of [`Param::ALL`] one after the other, `means 3N | log_scales
/// 3N | rotations 4N | opacity N | sh 3KN | latents DN` (`off_*` in common.wgsl).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct FieldShape {
    len: usize,
    sh_degree: u32,
    sh_coeffs: usize,
    latent_dim: usize,
    /// Floats per Gaussian of each array, in [`Param::ALL`] order
    /// ([`GaussianField::row_len`]).
    rows: [usize; 6],
}

impl FieldShape {
    fn of(field: &GaussianField) -> Self {
        Self {
            len: field.len(),
            sh_degree: field.sh_degree,
            sh_coeffs: field.sh_coeffs(),
            latent_dim: field.latent_dim,
            rows: Param::ALL.map(|p| field.row_len(p)),
        }
    }

    /// First float and length of `param`'s array in the packed field (and gradient).
    fn range(self, param: Param) -> std::ops::Range<usize> {
        let index = Param::ALL
            .iter()
            .position(|p| *p == param)
            .expect("every parameter is in Param::ALL");
        let start = self.len * self.rows[..index].iter().sum::<usize>();
        start..start + self.len * self.rows[index]
    }

    /// Floats of the packed field ([`pack_field`]).
    fn packed_len(self) -> usize {
        self.len * self.rows.iter().sum::<usize>()
    }

    /// Floats of the packed gradient: the packed field's layout, then the per-Gaussian
    /// densification statistics (screen-space gradient norm, radius).
    fn grad_len(self) -> usize {
        self.packed_len() + 2 * self.len
    }
}

/// The field as the kernels read it ([`FieldShape`]'s layout).
fn pack_field(field: &GaussianField) -> Vec<f32> {
    let mut packed = Vec::with_capacity(FieldShape::of(field).packed_len());
    for param in Param::ALL {
        packed.extend_from_slice(field.param(param));
    }
    packed
}

/// Where a forward reads the field from.
enum FieldSource<'a> {
    /// A host field, packed and uploaded for this render.
    Host(&'a GaussianField),
    /// A packed field already on the device ([`resident::DeviceTraining`]).
    Device(&'a wgpu::Buffer, FieldShape),
}

/// The per-render constants (`Params` in common.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    rot0: [f32; 4],
    rot1: [f32; 4],
    rot2: [f32; 4],
    trans: [f32; 4],
    intr: [f32; 4],
    lim: [f32; 4],
    centre: [f32; 4],
    image: [u32; 4],
    sizes: [u32; 4],
    layout: [u32; 4],
    misc: [u32; 4],
}

const NONE: u32 = u32::MAX;

impl Params {
    fn new(
        cam: &CamPre,
        camera: &Camera,
        field: FieldShape,
        layout: &FeatureLayout,
        pixel_count: usize,
    ) -> Self {
        let row = |k: usize| {
            let r = cam.rot.row(k);
            [r.x, r.y, r.z, 0.0]
        };
        let off = |o: Option<usize>| o.map_or(NONE, |v| v as u32);
        Self {
            rot0: row(0),
            rot1: row(1),
            rot2: row(2),
            trans: [cam.trans.x, cam.trans.y, cam.trans.z, cam.near_m],
            intr: [cam.fx, cam.fy, cam.cx, cam.cy],
            lim: [cam.lim_x_pos, cam.lim_x_neg, cam.lim_y_pos, cam.lim_y_neg],
            centre: [cam.centre.x, cam.centre.y, cam.centre.z, cam.blur_px2],
            image: [camera.width, camera.height, cam.tiles_x, cam.tiles_y],
            sizes: [
                field.len as u32,
                field.sh_degree,
                field.latent_dim as u32,
                pixel_count as u32,
            ],
            layout: [
                off(layout.rgb),
                off(layout.depth),
                off(layout.normal),
                off(layout.latent),
            ],
            misc: [field.sh_coeffs as u32, 0, cam.tiles_x * cam.tiles_y, 0],
        }
    }

    /// The constants of the compositing dispatch of the slice `(first value, width)`.
    fn for_slice(&self, (off, width): (usize, usize)) -> Self {
        let mut p = *self;
        p.misc[1] = off as u32;
        p.misc[3] = width as u32;
        p
    }
}

/// The field packed into a host field of `shape` (the inverse of [`pack_field`]).
fn unpack_field(values: &[f32], shape: FieldShape) -> Result<GaussianField, SplatError> {
    let mut field = GaussianField::new(shape.len, shape.sh_degree, shape.latent_dim)?;
    for param in Param::ALL {
        field
            .param_mut(param)
            .copy_from_slice(&values[shape.range(param)]);
    }
    Ok(field)
}

/// The packed gradient ([`FieldShape::grad_len`] floats) as a host gradient (the inverse of
/// [`pack_grad`]).
fn unpack_grad(all: &[f32], shape: FieldShape) -> FieldGrad {
    let n = shape.len;
    let mut out = FieldGrad::default();
    for param in Param::ALL {
        *out.param_mut(param) = all[shape.range(param)].to_vec();
    }
    let stats = shape.packed_len();
    out.mean2d_norm = all[stats..stats + n].to_vec();
    out.radius_px = all[stats + n..stats + 2 * n].to_vec();
    out
}

/// A host gradient in the packed gradient's layout ([`FieldShape::grad_len`]).
fn pack_grad(grad: &FieldGrad, shape: FieldShape) -> Vec<f32> {
    let mut packed = Vec::with_capacity(shape.grad_len());
    for param in Param::ALL {
        packed.extend_from_slice(grad.param(param));
    }
    packed.extend_from_slice(&grad.mean2d_norm);
    packed.extend_from_slice(&grad.radius_px);
    packed
}

/// What a wgpu forward keeps for its backward: device buffers, or the CPU rasterizer's state
/// for a render a software adapter could not composite within its loop bound (module docs).
pub struct GpuState {
    inner: StateKind,
}

enum StateKind {
    Device(DeviceState),
    /// The CPU rasterizer's state, and the device field it was rendered from (renders of a
    /// resident field; `None` for host fields).
    Host(ForwardState, Option<wgpu::Buffer>),
}

struct DeviceState {
    layout: FeatureLayout,
    shape: FieldShape,
    pixel_count: usize,
    sparse: bool,
    groups: u32,
    check: CheckMode,
    kernels: Arc<Kernels>,
    /// What the render was of, for a backward that has to run on the CPU (module docs).
    camera: Camera,
    channels: ChannelSet,
    samples: Option<Vec<[u32; 2]>>,
    params: wgpu::Buffer,
    /// Per slice of the packed features: `(first value, width)` and its constants.
    slices: Vec<((usize, usize), wgpu::Buffer)>,
    field: wgpu::Buffer,
    proj: wgpu::Buffer,
    feats: wgpu::Buffer,
    tile_offsets: wgpu::Buffer,
    entries: wgpu::Buffer,
    pixels: wgpu::Buffer,
    pixel_state: wgpu::Buffer,
    intersections: usize,
}

impl std::fmt::Debug for GpuState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.inner {
            StateKind::Device(d) => d.fmt(f),
            StateKind::Host(h, _) => f.debug_tuple("GpuState::Host").field(h).finish(),
        }
    }
}

impl std::fmt::Debug for DeviceState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuState")
            .field("gaussian_count", &self.shape.len)
            .field("pixel_count", &self.pixel_count)
            .field("intersections", &self.intersections)
            .finish()
    }
}

impl GpuState {
    /// Number of (tile, Gaussian) pairs binned.
    pub fn intersection_count(&self) -> usize {
        match &self.inner {
            StateKind::Device(d) => d.intersections,
            StateKind::Host(h, _) => h.intersection_count(),
        }
    }

    /// Whether the render ran on the device (false: on the CPU rasterizer, because a software
    /// adapter's loop bound would have cut it short; module docs).
    pub fn on_device(&self) -> bool {
        matches!(self.inner, StateKind::Device(_))
    }
}

/// The wgpu rasterizer: an open device plus the rasterizer settings (shared with the CPU
/// backend, whose conventions it follows).
#[derive(Clone, Debug)]
pub struct WgpuRasterizer {
    context: Arc<GpuContext>,
    /// Rasterizer settings.
    pub config: RasterConfig,
    /// What a call does when the device fails (default [`crate::DeviceFailure::Fail`]).
    pub on_failure: crate::DeviceFailure,
}

fn floats(bytes: &[u8]) -> Vec<f32> {
    bytemuck::pod_collect_to_vec(bytes)
}

impl WgpuRasterizer {
    /// A rasterizer on the adapter `request` names.
    pub fn open(request: &AdapterRequest, config: RasterConfig) -> Result<Self, SplatError> {
        Self::open_with_fault(request, config, None)
    }

    /// [`Self::open`] with `fault` injected (tests of the failure path).
    pub fn open_with_fault(
        request: &AdapterRequest,
        config: RasterConfig,
        fault: Option<Fault>,
    ) -> Result<Self, SplatError> {
        Ok(Self {
            context: Arc::new(GpuContext::open_with_fault(request, fault)?),
            config,
            on_failure: crate::DeviceFailure::default(),
        })
    }

    /// Under [`crate::DeviceFailure::Cpu`], a device error ([`SplatError::Gpu`]) gives the
    /// device up for the rest of the run; returns the error as it is.
    pub(crate) fn note_error(&self, e: SplatError) -> SplatError {
        if self.on_failure == crate::DeviceFailure::Cpu
            && let SplatError::Gpu { problem } = &e
        {
            self.context
                .give_up(format!("given up after an error: {problem}"));
        }
        e
    }

    /// `Ok` when the device call's error `e` is to be redone on the CPU (a device error under
    /// [`crate::DeviceFailure::Cpu`], which gives the device up), else `Err(e)`.
    fn fail_over(&self, e: SplatError) -> Result<(), SplatError> {
        match self.note_error(e) {
            SplatError::Gpu { .. } if self.on_failure == crate::DeviceFailure::Cpu => Ok(()),
            e => Err(e),
        }
    }

    /// The open device.
    pub fn context(&self) -> &GpuContext {
        &self.context
    }

    fn forward_impl(
        &self,
        source: FieldSource<'_>,
        camera: &Camera,
        channels: ChannelSet,
        pixels: Pixels<'_>,
    ) -> Result<(RenderOutput, GpuState), SplatError> {
        let shape = match &source {
            FieldSource::Host(field) => FieldShape::of(field),
            FieldSource::Device(_, shape) => *shape,
        };
        let layout = FeatureLayout::new(channels, shape.latent_dim);
        let dim = layout.dim;
        match &source {
            FieldSource::Host(field) => raster::validate_inputs(field, camera, &self.config)?,
            FieldSource::Device(..) => raster::validate_view(camera, &self.config)?,
        }
        let ctx = &*self.context;
        let cam = CamPre::new(camera, self.config.near_m, self.config.blur_px2);
        let n = shape.len;
        let tiles = (cam.tiles_x * cam.tiles_y) as usize;
        let (sparse, list, pixel_count, needed) = match pixels {
            Pixels::Full => (false, Vec::new(), camera.pixel_count(), vec![1u32; tiles]),
            Pixels::Sparse(samples) => {
                let mut needed = vec![0u32; tiles];
                let mut list = Vec::with_capacity(samples.len() * 2);
                for (index, &[u, v]) in samples.iter().enumerate() {
                    raster::check_sample(camera, index, [u, v])?;
                    needed[((v / TILE_SIZE) * cam.tiles_x + u / TILE_SIZE) as usize] = 1;
                    list.extend([u, v]);
                }
                (true, list, samples.len(), needed)
            }
        };
        let groups = if sparse {
            (pixel_count as u32).div_ceil(WORKGROUP)
        } else {
            tiles as u32
        };
        if groups.div_ceil(MAX_GROUPS) > MAX_GROUPS {
            return Err(gpu_error(format!(
                "{pixel_count} pixels exceed the dispatch limit"
            )));
        }
        let device = ctx
            .usable()
            .and_then(|()| ctx.kernels(dim))
            .and_then(|kernels| {
                ctx.guarded("wgpu forward", || {
                    let params = Params::new(&cam, camera, shape, &layout, pixel_count);
                    let params_buf = ctx.buffer_with(
                        "params",
                        bytemuck::bytes_of(&params),
                        wgpu::BufferUsages::UNIFORM,
                    );
                    let field_buf = match &source {
                        FieldSource::Host(field) => {
                            ctx.storage("field", bytemuck::cast_slice(&pack_field(field)))
                        }
                        FieldSource::Device(buffer, _) => (*buffer).clone(),
                    };
                    let needed_buf = ctx.storage("needed", bytemuck::cast_slice(&needed));
                    let pixels_buf = ctx.storage("pixels", bytemuck::cast_slice(&list));
                    let proj = ctx.zeroed("proj", n * PROJ * 4);
                    let rects = ctx.zeroed("rects", n * 16);
                    let feats = ctx.zeroed("feats", n * dim * 4);
                    let tile_counts = ctx.zeroed("tile counts", tiles * 4);
                    let tile_offsets = ctx.zeroed("tile offsets", (tiles + 1) * 4);
                    let cursors = ctx.zeroed("cursors", tiles * 4);

                    let mut encoder =
                        ctx.device
                            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                                label: Some("bin"),
                            });
                    let gaussian_groups = (n as u32).div_ceil(WORKGROUP);
                    ctx.dispatch(
                        &mut encoder,
                        &kernels,
                        "project",
                        &[
                            &params_buf,
                            &field_buf,
                            &needed_buf,
                            &proj,
                            &rects,
                            &feats,
                            &tile_counts,
                        ],
                        gaussian_groups,
                    );
                    let scan = [&params_buf, &tile_counts, &tile_offsets];
                    ctx.dispatch(&mut encoder, &kernels, "scan", &scan, 1);
                    // The total sits at index `tiles`: copy it to the front of a small buffer.
                    let total = ctx.zeroed("total", 4);
                    encoder.copy_buffer_to_buffer(&tile_offsets, (tiles * 4) as u64, &total, 0, 4);
                    let read = ctx.submit_and_read(encoder, &[(&total, 4)])?;
                    let intersections = bytemuck::pod_read_unaligned::<u32>(&read[0][..4]) as usize;

                    let entries = ctx.zeroed("entries", intersections * 8);
                    let out_feats = ctx.zeroed("out feats", pixel_count * dim * 4);
                    let pixel_state = ctx.zeroed("pixel state", pixel_count * 8);
                    let status = ctx.zeroed("status", 4);
                    let slice_params: Vec<((usize, usize), wgpu::Buffer)> = slices(dim)
                        .into_iter()
                        .map(|slice| {
                            let buffer = ctx.buffer_with(
                                "slice params",
                                bytemuck::bytes_of(&params.for_slice(slice)),
                                wgpu::BufferUsages::UNIFORM,
                            );
                            (slice, buffer)
                        })
                        .collect();
                    let mut encoder =
                        ctx.device
                            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                                label: Some("composite"),
                            });
                    ctx.dispatch(
                        &mut encoder,
                        &kernels,
                        "emit",
                        &[
                            &params_buf,
                            &proj,
                            &rects,
                            &needed_buf,
                            &tile_offsets,
                            &cursors,
                            &entries,
                        ],
                        gaussian_groups,
                    );
                    let sort = [&params_buf, &tile_offsets, &entries];
                    ctx.dispatch(&mut encoder, &kernels, "sort_tiles", &sort, tiles as u32);
                    for (_, slice_buf) in &slice_params {
                        // The sparse kernel binds the same buffers plus the pixel list.
                        let mut composite = vec![
                            slice_buf,
                            &proj,
                            &feats,
                            &tile_offsets,
                            &entries,
                            &out_feats,
                            &pixel_state,
                        ];
                        let entry = if sparse {
                            composite.push(&pixels_buf);
                            "forward"
                        } else {
                            "forward_tile"
                        };
                        composite.push(&status);
                        ctx.dispatch(&mut encoder, &kernels, entry, &composite, groups);
                    }
                    let read = ctx.submit_and_read(
                        encoder,
                        &[
                            (&out_feats, pixel_count * dim * 4),
                            (&pixel_state, pixel_count * 8),
                            (&status, 4),
                        ],
                    )?;
                    if ctx.is_software() && bytemuck::pod_read_unaligned::<u32>(&read[2][..4]) != 0
                    {
                        return Ok(None);
                    }
                    let composited = floats(&read[0]);
                    let states: Vec<u32> = bytemuck::pod_collect_to_vec(&read[1]);
                    let mut output = RenderOutput::zeros(pixel_count, channels, shape.latent_dim);
                    for o in 0..pixel_count {
                        raster::scatter_pixel(
                            &mut output,
                            &layout,
                            o,
                            &composited[o * dim..(o + 1) * dim],
                        );
                        output.alpha[o] = 1.0 - f32::from_bits(states[2 * o]);
                    }
                    let state = DeviceState {
                        layout,
                        shape,
                        pixel_count,
                        sparse,
                        groups,
                        check: self.config.check,
                        kernels: kernels.clone(),
                        camera: *camera,
                        channels,
                        samples: match pixels {
                            Pixels::Full => None,
                            Pixels::Sparse(samples) => Some(samples.to_vec()),
                        },
                        params: params_buf,
                        slices: slice_params,
                        field: field_buf,
                        proj,
                        feats,
                        tile_offsets,
                        entries,
                        pixels: pixels_buf,
                        pixel_state,
                        intersections,
                    };
                    Ok(Some((
                        output,
                        GpuState {
                            inner: StateKind::Device(state),
                        },
                    )))
                })
            });
        match device {
            Ok(Some(done)) => return Ok(done),
            // A software adapter's loop bound would have cut the compositing short: the CPU.
            Ok(None) => {
                ctx.cpu_forwards.fetch_add(1, Ordering::Relaxed);
            }
            // A device-resident field is lost with the device: the training's caller restarts
            // it ([`crate::Backend::retry_on_cpu`]).
            Err(e) if matches!(source, FieldSource::Device(..)) => return Err(self.note_error(e)),
            // The device failed, under the CPU policy: the CPU.
            Err(e) => {
                self.fail_over(e)?;
                ctx.failover_forwards.fetch_add(1, Ordering::Relaxed);
            }
        }
        let (field, origin) = match source {
            FieldSource::Host(field) => (std::borrow::Cow::Borrowed(field), None),
            FieldSource::Device(buffer, shape) => (
                std::borrow::Cow::Owned(ctx.read_field(buffer, shape)?),
                Some(buffer.clone()),
            ),
        };
        let (output, state) = raster::forward(&field, camera, channels, pixels, &self.config)?;
        Ok((
            output,
            GpuState {
                inner: StateKind::Host(state, origin),
            },
        ))
    }

    fn backward_impl(
        &self,
        field: &GaussianField,
        state: &GpuState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        let state = match &state.inner {
            StateKind::Host(h, _) => return raster::backward(field, h, grad),
            StateKind::Device(d) => d,
        };
        raster::check_backward_inputs(
            (field.len(), field.latent_dim),
            state.shape.len,
            state.pixel_count,
            grad,
        )?;
        let ctx = &*self.context;
        if !ctx.backward_on_device() {
            return self.backward_on_cpu(field, state, grad);
        }
        let shape = state.shape;
        let grad_len = shape.grad_len();
        let out = ctx.usable().and_then(|()| {
            ctx.guarded("wgpu backward", || {
                let grad_buf = ctx.zeroed("grad", grad_len * 4);
                let status = self.submit_backward(state, grad, &grad_buf)?;
                let encoder = ctx
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("backward readback"),
                    });
                let read =
                    ctx.submit_and_read(encoder, &[(&grad_buf, grad_len * 4), (&status, 4)])?;
                if ctx.is_software() && bytemuck::pod_read_unaligned::<u32>(&read[1][..4]) != 0 {
                    return Ok(None);
                }
                Ok(Some(unpack_grad(&floats(&read[0]), shape)))
            })
        });
        let out = match out {
            Ok(Some(out)) => out,
            // A software adapter's loop bound would have cut the walk short: the CPU.
            Ok(None) => self.backward_on_cpu(field, state, grad)?,
            // The device failed, under the CPU policy: the CPU.
            Err(e) => {
                self.fail_over(e)?;
                ctx.failover_backwards.fetch_add(1, Ordering::Relaxed);
                self.cpu_backward(field, state, grad)?
            }
        };
        if state.check == CheckMode::Finite {
            out.check_finite(field)?;
        }
        Ok(out)
    }

    /// The backward of a device render on the CPU rasterizer (its forward state rebuilt), for
    /// a walk a software adapter's loop bound would cut short.
    fn backward_on_cpu(
        &self,
        field: &GaussianField,
        state: &DeviceState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        self.context.cpu_backwards.fetch_add(1, Ordering::Relaxed);
        self.cpu_backward(field, state, grad)
    }

    /// The backward of a device render on the CPU rasterizer, its forward state rebuilt.
    fn cpu_backward(
        &self,
        field: &GaussianField,
        state: &DeviceState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        let pixels = match &state.samples {
            Some(samples) => Pixels::Sparse(samples),
            None => Pixels::Full,
        };
        let (_, host) =
            raster::forward(field, &state.camera, state.channels, pixels, &self.config)?;
        raster::backward(field, &host, grad)
    }

    /// Submits the backward of the render `state` saved, for d loss / d outputs `grad`, into
    /// `grad_buf` (the packed gradient, [`FieldShape::grad_len`] floats, zeroed first): one
    /// compositing dispatch per slice of the packed features (each with its own part of the
    /// image gradients, uploaded in turn), then the projection backward. Returns the status
    /// buffer the compositing kernels raise past the loop budget.
    fn submit_backward(
        &self,
        state: &DeviceState,
        grad: &RenderOutput,
        grad_buf: &wgpu::Buffer,
    ) -> Result<wgpu::Buffer, SplatError> {
        let ctx = &*self.context;
        let p = state.pixel_count;
        let dim = state.layout.dim;
        let n = state.shape.len;
        let kernels = &state.kernels;
        let rows = ctx.zeroed("rows", n * (GEOM + dim) * 4);
        let status = ctx.zeroed("status", 4);
        let mut encoder = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("backward"),
            });
        encoder.clear_buffer(grad_buf, 0, None);
        let mut row = vec![0.0f32; dim];
        for ((off, width), slice_buf) in &state.slices {
            let (off, width) = (*off, *width);
            // Per pixel: d features of the slice, d alpha (with the first slice only: the
            // alpha term of the geometry gradient is counted once), and `width` zeros the
            // kernels use as scratch.
            let stride = 2 * width + 1;
            let mut packed = vec![0.0f32; p * stride];
            for (o, dst) in packed.chunks_exact_mut(stride).enumerate() {
                let g_alpha = raster::gather_grad(grad, &state.layout, o, &mut row);
                dst[..width].copy_from_slice(&row[off..off + width]);
                dst[width] = if off == 0 { g_alpha } else { 0.0 };
            }
            let grad_out = ctx.storage("grad out", bytemuck::cast_slice(&packed));
            drop(packed);
            // The sparse kernel binds the same buffers plus the pixel list.
            let mut composite = vec![
                slice_buf,
                &state.proj,
                &state.feats,
                &state.tile_offsets,
                &state.entries,
                &grad_out,
                &state.pixel_state,
                &rows,
            ];
            let entry = if state.sparse {
                composite.push(&state.pixels);
                "backward_pixels"
            } else {
                "backward_tile"
            };
            composite.push(&status);
            ctx.dispatch(&mut encoder, kernels, entry, &composite, state.groups);
            // One slice's image gradients on the device at a time.
            let done = std::mem::replace(
                &mut encoder,
                ctx.device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("backward"),
                    }),
            );
            ctx.submit(done.finish())?;
        }
        ctx.dispatch(
            &mut encoder,
            kernels,
            "backward_gaussians",
            &[&state.params, &state.field, &state.proj, &rows, grad_buf],
            (n as u32).div_ceil(WORKGROUP),
        );
        ctx.submit(encoder.finish())?;
        Ok(status)
    }
}

impl crate::backend::Rasterizer for WgpuRasterizer {
    type State = GpuState;

    fn forward(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
    ) -> Result<(RenderOutput, GpuState), SplatError> {
        self.forward_impl(FieldSource::Host(field), camera, channels, Pixels::Full)
    }

    fn forward_sparse(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
        pixels: &[[u32; 2]],
    ) -> Result<(RenderOutput, GpuState), SplatError> {
        self.forward_impl(
            FieldSource::Host(field),
            camera,
            channels,
            Pixels::Sparse(pixels),
        )
    }

    fn backward(
        &self,
        field: &GaussianField,
        state: &GpuState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        self.backward_impl(field, state, grad)
    }

    fn backward_sparse(
        &self,
        field: &GaussianField,
        state: &GpuState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        self.backward_impl(field, state, grad)
    }
}
