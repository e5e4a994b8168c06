//! Adapter and device: picks the best adapter (a discrete GPU when there is one, else Mesa's
//! lavapipe), enables float atomics where the adapter has them, and reads back buffers.

use crate::sim::error::SimError;

use super::shaders::AtomicsMode;

/// A wgpu device and queue with what the kernels need to know about the adapter.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    /// The adapter offers `SHADER_FLOAT32_ATOMIC` (and it is enabled on the device).
    pub float_atomics: bool,
}

fn unavailable(message: String) -> SimError {
    SimError::BackendUnavailable(message)
}

impl GpuContext {
    /// Opens the first high-performance adapter wgpu finds (`WGPU_ADAPTER_NAME` and
    /// `WGPU_BACKEND` select another). A clear error when there is none.
    pub fn new() -> Result<GpuContext, SimError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter =
            pollster::block_on(wgpu::util::initialize_adapter_from_env_or_default(&instance, None)).map_err(|e| {
                unavailable(format!(
                    "gpu backend: no GPU adapter found ({e}); install a Vulkan driver (on machines without a GPU, \
                     Mesa's lavapipe: `apt-get install mesa-vulkan-drivers libvulkan1`) or use `backend = \"cpu\"`"
                ))
            })?;
        let info = adapter.get_info();
        let float_atomics = adapter.features().contains(wgpu::Features::SHADER_FLOAT32_ATOMIC);
        let mut features = wgpu::Features::empty();
        if float_atomics {
            features |= wgpu::Features::SHADER_FLOAT32_ATOMIC;
        }
        let limits = adapter.limits();
        if limits.max_storage_buffers_per_shader_stage < 13 {
            return Err(unavailable(format!(
                "gpu backend: adapter `{}` allows {} storage buffers per shader stage; the MPM kernels need 13",
                info.name, limits.max_storage_buffers_per_shader_stage
            )));
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("splatbake mpm"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| unavailable(format!("gpu backend: adapter `{}` refused a device: {e}", info.name)))?;
        Ok(GpuContext { device, queue, info, limits, float_atomics })
    }

    /// "gpu: <adapter> (<backend>)".
    pub fn adapter_name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }

    /// The accumulator variant: fixed point when asked for determinism, else native float
    /// atomics, else compare-exchange. `SPLATBAKE_GPU_ATOMICS=cas|fixed` overrides (to time
    /// the compare-exchange path on adapters that have float atomics).
    pub fn atomics_mode(&self, deterministic: bool) -> AtomicsMode {
        if deterministic {
            return AtomicsMode::FixedPoint;
        }
        match std::env::var("SPLATBAKE_GPU_ATOMICS").as_deref() {
            Ok("cas") => AtomicsMode::CompareExchange,
            Ok("fixed") => AtomicsMode::FixedPoint,
            _ if self.float_atomics => AtomicsMode::Float,
            _ => AtomicsMode::CompareExchange,
        }
    }

    /// Blocks until the queue is idle.
    pub fn wait(&self) -> Result<(), SimError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| unavailable(format!("gpu backend: device lost while waiting: {e}")))
    }

    /// Copies `size` bytes of `src` into host memory (through a staging buffer).
    pub fn read_buffer(&self, src: &wgpu::Buffer, size: u64) -> Result<Vec<u8>, SimError> {
        let size = size.div_ceil(wgpu::COPY_BUFFER_ALIGNMENT) * wgpu::COPY_BUFFER_ALIGNMENT;
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("readback") });
        enc.copy_buffer_to_buffer(src, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv()
            .map_err(|e| unavailable(format!("gpu backend: readback never completed: {e}")))?
            .map_err(|e| unavailable(format!("gpu backend: readback failed: {e}")))?;
        let bytes = staging
            .get_mapped_range(..)
            .map_err(|e| unavailable(format!("gpu backend: readback mapping failed: {e}")))?
            .to_vec();
        staging.unmap();
        Ok(bytes)
    }
}
