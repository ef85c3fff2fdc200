//! Training with the field on the device: the packed field, its gradient and the Adam state
//! (moments and gradient accumulators) live in device buffers for the whole training, and the
//! `adam` kernel (adam.wgsl) steps them. What crosses the bus per iteration is what the host's
//! losses need: the rendered images down, d loss / d images up. The trained field comes back
//! once, at the end ([`DeviceTraining::field`]).
//!
//! The optimiser is [`crate::optim::Adam`]'s arithmetic per element (the same update, the same
//! per-group schedules, bias corrections and gradient accumulation, all computed on the host in
//! the same `f32` functions), so a device-resident training follows the host one to float
//! rounding. What it does not do: densification (it needs the gradients and the field on the
//! host; callers that densify train through [`crate::Rasterizer`] instead), and the per-step
//! finite check of the field (a NaN in the field reaches the rendered images, so the caller's
//! loss check sees it one iteration later).

use super::{
    FieldShape, FieldSource, GpuState, StateKind, WORKGROUP, WgpuRasterizer, pack_field, pack_grad,
};
use crate::camera::Camera;
use crate::channels::{ChannelSet, RenderOutput};
use crate::error::SplatError;
use crate::field::GaussianField;
use crate::optim::AdamConfig;
use crate::raster::{self, Pixels};

/// The per-group constants of one `adam` dispatch (`AdamParams` in adam.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct AdamParams {
    range: [u32; 4],
    coeffs: [f32; 4],
    bias: [f32; 4],
}

/// Host-side counters of one Adam group (the moments are on the device).
#[derive(Clone, Copy, Debug, Default)]
struct GroupCounters {
    accumulated: u32,
    updates: u32,
}

/// A field, its gradient and its Adam state held on the device for a training loop:
/// `forward` renders the resident field, `backward` leaves d loss / d field on the device, and
/// `step` applies Adam there. Built by [`crate::Backend::resident_training`].
pub struct DeviceTraining {
    rasterizer: WgpuRasterizer,
    shape: FieldShape,
    config: AdamConfig,
    counters: Vec<GroupCounters>,
    field: wgpu::Buffer,
    grad: wgpu::Buffer,
    m: wgpu::Buffer,
    v: wgpu::Buffer,
    acc: wgpu::Buffer,
    adam: wgpu::ComputePipeline,
    /// Per Adam group, its `AdamParams` uniform.
    group_params: Vec<wgpu::Buffer>,
    /// A backward wrote `grad` and no step has used it yet.
    gradient_pending: bool,
}

impl std::fmt::Debug for DeviceTraining {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeviceTraining")
            .field("gaussians", &self.shape.len)
            .field("adapter", &self.rasterizer.context().adapter_name())
            .finish()
    }
}

impl DeviceTraining {
    /// Uploads `field` and zero Adam state for `config`.
    pub fn new(
        rasterizer: &WgpuRasterizer,
        field: &GaussianField,
        config: &AdamConfig,
    ) -> Result<Self, SplatError> {
        field.validate()?;
        field.check_finite()?;
        let shape = FieldShape::of(field);
        let ctx = rasterizer.context();
        ctx.usable()?;
        let adam = ctx.adam_pipeline().map_err(|e| rasterizer.note_error(e))?;
        ctx.guarded("uploading the field for device training", || {
            let bytes = shape.packed_len() * 4;
            // One uniform per group, rewritten before each step.
            let group_params = config
                .groups
                .iter()
                .map(|_| {
                    ctx.device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some("adam params"),
                        size: size_of::<AdamParams>() as u64,
                        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    })
                })
                .collect();
            Ok(Self {
                rasterizer: rasterizer.clone(),
                shape,
                config: config.clone(),
                counters: vec![GroupCounters::default(); config.groups.len()],
                field: ctx.storage("resident field", bytemuck::cast_slice(&pack_field(field))),
                grad: ctx.zeroed("resident grad", shape.grad_len() * 4),
                m: ctx.zeroed("adam m", bytes),
                v: ctx.zeroed("adam v", bytes),
                acc: ctx.zeroed("adam accumulator", bytes),
                adam,
                group_params,
                gradient_pending: false,
            })
        })
        .map_err(|e| rasterizer.note_error(e))
    }

    /// Number of Gaussians.
    pub fn len(&self) -> usize {
        self.shape.len
    }

    /// Whether the field has no Gaussian.
    pub fn is_empty(&self) -> bool {
        self.shape.len == 0
    }

    /// Renders every pixel of the resident field.
    pub fn forward(
        &self,
        camera: &Camera,
        channels: ChannelSet,
    ) -> Result<(RenderOutput, GpuState), SplatError> {
        self.rasterizer.forward_impl(
            FieldSource::Device(&self.field, self.shape),
            camera,
            channels,
            Pixels::Full,
        )
    }

    /// Renders only `pixels` of the resident field.
    pub fn forward_sparse(
        &self,
        camera: &Camera,
        channels: ChannelSet,
        pixels: &[[u32; 2]],
    ) -> Result<(RenderOutput, GpuState), SplatError> {
        self.rasterizer.forward_impl(
            FieldSource::Device(&self.field, self.shape),
            camera,
            channels,
            Pixels::Sparse(pixels),
        )
    }

    /// d loss / d field of the render `state` saved, left in the device's gradient buffer for
    /// the next [`Self::step`]. Refused when the state comes from another field, or when the
    /// previous gradient has not been stepped yet.
    /// A render the backend made on the CPU (a software adapter's loop bound, module docs of
    /// [`super`]) is differentiated there, and its gradient uploaded.
    pub fn backward(&mut self, state: &GpuState, grad: &RenderOutput) -> Result<(), SplatError> {
        if self.gradient_pending {
            return Err(SplatError::StateMismatch {
                problem: "the previous gradient has not been stepped yet".into(),
            });
        }
        let state = match &state.inner {
            StateKind::Device(state) => state,
            StateKind::Host(host, origin) => {
                if origin.as_ref() != Some(&self.field) {
                    return Err(SplatError::StateMismatch {
                        problem: "the forward state was rendered on the host from another field"
                            .into(),
                    });
                }
                let field = self.field()?;
                let host_grad = raster::backward(&field, host, grad)?;
                return self.upload_grad(&host_grad);
            }
        };
        if state.field != self.field {
            return Err(SplatError::StateMismatch {
                problem: "the forward state comes from another field".into(),
            });
        }
        if self.gradient_pending {
            return Err(SplatError::StateMismatch {
                problem: "the previous gradient has not been stepped yet".into(),
            });
        }
        raster::check_backward_inputs(
            (self.shape.len, self.shape.latent_dim),
            state.shape.len,
            state.pixel_count,
            grad,
        )?;
        let ctx = self.rasterizer.context();
        ctx.usable()?;
        let on_device = ctx.backward_on_device()
            && ctx
                .guarded("wgpu resident backward", || {
                    let status = self.rasterizer.submit_backward(state, grad, &self.grad)?;
                    if !ctx.is_software() {
                        return Ok(true);
                    }
                    let encoder =
                        ctx.device
                            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                                label: Some("backward status"),
                            });
                    let read = ctx.submit_and_read(encoder, &[(&status, 4)])?;
                    Ok(bytemuck::pod_read_unaligned::<u32>(&read[0][..4]) == 0)
                })
                .map_err(|e| self.rasterizer.note_error(e))?;
        if !on_device {
            // A software adapter's loop bound would have cut the walk short: the CPU.
            let field = self.field()?;
            let host_grad = self.rasterizer.backward_on_cpu(&field, state, grad)?;
            return self.upload_grad(&host_grad);
        }
        self.gradient_pending = true;
        Ok(())
    }

    /// A gradient computed on the host, written to the device's gradient buffer for the next
    /// [`Self::step`].
    fn upload_grad(&mut self, grad: &crate::field::FieldGrad) -> Result<(), SplatError> {
        let ctx = self.rasterizer.context();
        let packed = pack_grad(grad, self.shape);
        ctx.usable()?;
        ctx.guarded("uploading a host gradient", || {
            ctx.queue
                .write_buffer(&self.grad, 0, bytemuck::cast_slice(&packed));
            Ok(())
        })
        .map_err(|e| self.rasterizer.note_error(e))?;
        self.gradient_pending = true;
        Ok(())
    }

    /// One Adam step at iteration `step` (which sets the learning rates) with the gradient of
    /// the last [`Self::backward`]; as [`crate::optim::Adam::step`], a group that accumulates
    /// over several steps only adds the gradient until its step count is reached.
    pub fn step(&mut self, step: u32) -> Result<(), SplatError> {
        if !self.gradient_pending {
            return Err(SplatError::StateMismatch {
                problem: "an Adam step needs a backward first".into(),
            });
        }
        let (b1, b2, eps) = (self.config.beta1, self.config.beta2, self.config.eps);
        let ctx = self.rasterizer.context();
        ctx.usable()?;
        ctx.guarded("wgpu Adam step", || {
            let mut encoder = ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("adam"),
                });
            for ((g, c), uniform) in self
                .config
                .groups
                .iter()
                .zip(&mut self.counters)
                .zip(&self.group_params)
            {
                let range = self.shape.range(g.param);
                c.accumulated += 1;
                let update = c.accumulated >= g.accumulate_steps.max(1);
                let (lr, bc1, bc2) = if update {
                    c.accumulated = 0;
                    c.updates += 1;
                    (
                        g.lr.at(step),
                        1.0 - b1.powi(c.updates as i32),
                        1.0 - b2.powi(c.updates as i32),
                    )
                } else {
                    (0.0, 1.0, 1.0)
                };
                let params = AdamParams {
                    range: [range.start as u32, range.len() as u32, u32::from(update), 0],
                    coeffs: [b1, b2, eps, lr],
                    bias: [bc1, bc2, 0.0, 0.0],
                };
                // Queued writes land before the submission below.
                ctx.queue
                    .write_buffer(uniform, 0, bytemuck::bytes_of(&params));
                ctx.dispatch_pipeline(
                    &mut encoder,
                    &self.adam,
                    "adam",
                    &[
                        uniform,
                        &self.field,
                        &self.grad,
                        &self.m,
                        &self.v,
                        &self.acc,
                    ],
                    (range.len() as u32).div_ceil(WORKGROUP),
                );
            }
            ctx.submit(encoder.finish())
        })
        .map_err(|e| self.rasterizer.note_error(e))?;
        self.gradient_pending = false;
        Ok(())
    }

    /// The trained field, read back from the device.
    pub fn field(&self) -> Result<GaussianField, SplatError> {
        let field = self
            .rasterizer
            .context()
            .read_field(&self.field, self.shape)
            .map_err(|e| self.rasterizer.note_error(e))?;
        field.check_finite()?;
        Ok(field)
    }
}
