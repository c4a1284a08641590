//! A Vulkan compute device through `ash` (no wgpu): the instance and device, storage
//! buffers in host-visible memory, one dispatch at a time. Validation messages (with the
//! Khronos layer on) are collected, and a run that produced any fails.

use ash::vk;
use std::ffi::{c_void, CStr};
use std::sync::{Arc, Mutex};

/// Why Vulkan could not run a shader.
#[derive(Debug, Clone, PartialEq)]
pub struct VulkanError(pub String);

impl std::fmt::Display for VulkanError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for VulkanError {}

fn vk_err(what: &str) -> impl Fn(vk::Result) -> VulkanError + '_ {
    move |r| VulkanError(format!("Vulkan: {what} failed: {r}"))
}

/// How long a dispatch may take before the run gives up on the device.
const DISPATCH_TIMEOUT_NS: u64 = 600_000_000_000;

const VALIDATION: &CStr = c"VK_LAYER_KHRONOS_validation";

/// An open Vulkan device with one compute queue.
pub struct Device {
    _entry: ash::Entry,
    instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    messages: Arc<Mutex<Vec<String>>>,
    physical: vk::PhysicalDevice,
    device: ash::Device,
    queue: vk::Queue,
    family: u32,
    pub name: String,
    pub driver: String,
    max_range: u64,
    /// `shaderBufferInt64Atomics`: 64-bit atomics on storage buffers.
    pub int64_atomics: bool,
    lock: Mutex<()>,
}

unsafe extern "system" fn on_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    if severity.intersects(
        vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
            | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
    ) {
        // SAFETY: the loader passes a valid callback record, and `user` is the messages
        // list the device owns for as long as the messenger lives.
        let (msg, list) = unsafe {
            let d = &*data;
            let msg = if d.p_message.is_null() {
                String::new()
            } else {
                CStr::from_ptr(d.p_message).to_string_lossy().into_owned()
            };
            (msg, &*(user as *const Mutex<Vec<String>>))
        };
        list.lock().unwrap_or_else(|p| p.into_inner()).push(msg);
    }
    vk::FALSE
}

impl Device {
    /// Opens the first Vulkan device with a compute queue. `validation` asks for the
    /// Khronos validation layer (an error if it is not installed).
    pub fn open(validation: bool) -> Result<Device, VulkanError> {
        // SAFETY: loading the system's Vulkan loader; ash checks the entry points it needs.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| {
            VulkanError(format!(
                "no Vulkan loader ({e}): install a Vulkan driver (on Debian, \
                 `mesa-vulkan-drivers` gives lavapipe, a CPU device)"
            ))
        })?;
        // SAFETY: plain queries of the loader.
        let layers = unsafe { entry.enumerate_instance_layer_properties() }
            .map_err(vk_err("listing layers"))?;
        let has_layer = layers
            .iter()
            .any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION));
        if validation && !has_layer {
            return Err(VulkanError(
                "the Khronos validation layer is not installed (Debian: `vulkan-validationlayers`)"
                    .into(),
            ));
        }
        let exts = unsafe { entry.enumerate_instance_extension_properties(None) }
            .map_err(vk_err("listing extensions"))?;
        let debug_name = ash::ext::debug_utils::NAME;
        let has_debug = exts
            .iter()
            .any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == debug_name));
        let app = vk::ApplicationInfo::default()
            .application_name(c"rtx")
            .api_version(vk::make_api_version(0, 1, 2, 0));
        let layer_names = if validation {
            vec![VALIDATION.as_ptr()]
        } else {
            vec![]
        };
        let ext_names = if has_debug {
            vec![debug_name.as_ptr()]
        } else {
            vec![]
        };
        let ci = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layer_names)
            .enabled_extension_names(&ext_names);
        // SAFETY: the create info and the names it points to outlive the call.
        let instance =
            unsafe { entry.create_instance(&ci, None) }.map_err(vk_err("creating an instance"))?;
        let messages = Arc::new(Mutex::new(Vec::new()));
        let debug = if has_debug {
            let du = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                        | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                )
                .pfn_user_callback(Some(on_message))
                .user_data(Arc::as_ptr(&messages) as *mut c_void);
            // SAFETY: `messages` lives in the device, which destroys the messenger first.
            let m = unsafe { du.create_debug_utils_messenger(&info, None) }
                .map_err(vk_err("creating the debug messenger"))?;
            Some((du, m))
        } else {
            None
        };
        let fail = |instance: &ash::Instance, debug: &Option<_>, e: VulkanError| {
            destroy_instance(instance, debug);
            e
        };
        // SAFETY: queries of a live instance.
        let physicals = unsafe { instance.enumerate_physical_devices() }
            .map_err(vk_err("listing devices"))
            .map_err(|e| fail(&instance, &debug, e))?;
        let mut found = None;
        for p in physicals {
            let families = unsafe { instance.get_physical_device_queue_family_properties(p) };
            if let Some(f) = families
                .iter()
                .position(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE))
            {
                found = Some((p, f as u32));
                break;
            }
        }
        let Some((physical, family)) = found else {
            return Err(fail(
                &instance,
                &debug,
                VulkanError("no Vulkan device with a compute queue".into()),
            ));
        };
        let props = unsafe { instance.get_physical_device_properties(physical) };
        let name = props
            .device_name_as_c_str()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut driver_props = vk::PhysicalDeviceDriverProperties::default();
        let mut p2 = vk::PhysicalDeviceProperties2::default().push_next(&mut driver_props);
        unsafe { instance.get_physical_device_properties2(physical, &mut p2) };
        let driver = driver_props
            .driver_info_as_c_str()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let supported = unsafe { instance.get_physical_device_features(physical) };
        let features = vk::PhysicalDeviceFeatures::default()
            .shader_float64(supported.shader_float64 == vk::TRUE)
            .shader_int64(supported.shader_int64 == vk::TRUE);
        // 64-bit atomics on storage buffers (core in Vulkan 1.2), where the device has them.
        let mut has_atomic64 = vk::PhysicalDeviceShaderAtomicInt64Features::default();
        let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut has_atomic64);
        unsafe { instance.get_physical_device_features2(physical, &mut f2) };
        let int64_atomics = has_atomic64.shader_buffer_int64_atomics == vk::TRUE;
        let mut atomic64 = vk::PhysicalDeviceShaderAtomicInt64Features::default()
            .shader_buffer_int64_atomics(int64_atomics);
        let prio = [1.0f32];
        let qci = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family)
            .queue_priorities(&prio)];
        let dci = vk::DeviceCreateInfo::default()
            .queue_create_infos(&qci)
            .enabled_features(&features)
            .push_next(&mut atomic64);
        // SAFETY: the create info outlives the call; the device is destroyed in Drop.
        let device = unsafe { instance.create_device(physical, &dci, None) }
            .map_err(vk_err("creating the device"))
            .map_err(|e| fail(&instance, &debug, e))?;
        let queue = unsafe { device.get_device_queue(family, 0) };
        Ok(Device {
            _entry: entry,
            instance,
            debug,
            messages,
            physical,
            device,
            queue,
            family,
            name,
            driver,
            max_range: props.limits.max_storage_buffer_range as u64,
            int64_atomics,
            lock: Mutex::new(()),
        })
    }

    /// Validation messages since the last call.
    pub fn take_messages(&self) -> Vec<String> {
        std::mem::take(&mut *self.messages.lock().unwrap_or_else(|p| p.into_inner()))
    }

    /// Runs `words` (a compute shader with entry point `main`) over `groups` workgroups,
    /// with `buffers[i]` as the storage buffer of binding `i`, read back in place; a binding
    /// `i` with `shares[i] = Some(j)` (an earlier one) is bound to binding `j`'s buffer, and
    /// its own entry is left empty.
    pub fn run(
        &self,
        words: &[u32],
        buffers: &mut [Vec<u32>],
        shares: &[Option<usize>],
        groups: [u32; 2],
    ) -> Result<(), VulkanError> {
        let _one_at_a_time = self.lock.lock().unwrap_or_else(|p| p.into_inner());
        for (i, b) in buffers.iter().enumerate() {
            if 4 * b.len() as u64 > self.max_range {
                return Err(VulkanError(format!(
                    "binding {i} holds {} bytes, more than the device's largest storage \
                     buffer ({} bytes)",
                    4 * b.len(),
                    self.max_range
                )));
            }
        }
        let mut res = Resources::default();
        let out = self.run_with(&mut res, words, buffers, shares, groups);
        res.destroy(&self.device);
        out?;
        let msgs = self.take_messages();
        if !msgs.is_empty() {
            return Err(VulkanError(format!(
                "the Vulkan validation layer reported:\n{}",
                msgs.join("\n")
            )));
        }
        Ok(())
    }

    fn run_with(
        &self,
        res: &mut Resources,
        words: &[u32],
        buffers: &mut [Vec<u32>],
        shares: &[Option<usize>],
        groups: [u32; 2],
    ) -> Result<(), VulkanError> {
        let shared = |i: usize| shares.get(i).copied().flatten();
        let d = &self.device;
        let mem_props = unsafe {
            self.instance
                .get_physical_device_memory_properties(self.physical)
        };
        // SAFETY (this function): every handle is created here from the live device, kept in
        // `res`, and destroyed by the caller after the queue is idle.
        for b in buffers.iter() {
            let size = (4 * b.len()).max(16) as u64;
            let bci = vk::BufferCreateInfo::default()
                .size(size)
                .usage(vk::BufferUsageFlags::STORAGE_BUFFER)
                .sharing_mode(vk::SharingMode::EXCLUSIVE);
            let buf =
                unsafe { d.create_buffer(&bci, None) }.map_err(vk_err("creating a buffer"))?;
            res.buffers.push(buf);
            let req = unsafe { d.get_buffer_memory_requirements(buf) };
            let want =
                vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
            let Some(ty) = (0..mem_props.memory_type_count).find(|&i| {
                req.memory_type_bits & (1 << i) != 0
                    && mem_props.memory_types[i as usize]
                        .property_flags
                        .contains(want)
            }) else {
                return Err(VulkanError(
                    "the device has no host-visible, coherent memory for a storage buffer".into(),
                ));
            };
            let ai = vk::MemoryAllocateInfo::default()
                .allocation_size(req.size)
                .memory_type_index(ty);
            let mem =
                unsafe { d.allocate_memory(&ai, None) }.map_err(vk_err("allocating memory"))?;
            res.memory.push(mem);
            unsafe { d.bind_buffer_memory(buf, mem, 0) }.map_err(vk_err("binding memory"))?;
            let ptr = unsafe { d.map_memory(mem, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty()) }
                .map_err(vk_err("mapping memory"))?;
            unsafe { std::ptr::copy_nonoverlapping(b.as_ptr(), ptr as *mut u32, b.len()) };
            res.mapped.push(ptr as *mut u32);
        }
        let smi = vk::ShaderModuleCreateInfo::default().code(words);
        res.module = unsafe { d.create_shader_module(&smi, None) }
            .map_err(vk_err("creating the shader module"))?;
        let bindings: Vec<vk::DescriptorSetLayoutBinding> = (0..buffers.len() as u32)
            .map(|i| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(i)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let dsl = vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings);
        res.set_layout = unsafe { d.create_descriptor_set_layout(&dsl, None) }
            .map_err(vk_err("creating the descriptor set layout"))?;
        let layouts = [res.set_layout];
        let pli = vk::PipelineLayoutCreateInfo::default().set_layouts(&layouts);
        res.layout = unsafe { d.create_pipeline_layout(&pli, None) }
            .map_err(vk_err("creating the pipeline layout"))?;
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(res.module)
            .name(c"main");
        let cpi = [vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(res.layout)];
        res.pipeline = unsafe { d.create_compute_pipelines(vk::PipelineCache::null(), &cpi, None) }
            .map_err(|(_, r)| vk_err("creating the compute pipeline")(r))?[0];
        let sizes = [vk::DescriptorPoolSize::default()
            .ty(vk::DescriptorType::STORAGE_BUFFER)
            .descriptor_count(buffers.len() as u32)];
        let dpi = vk::DescriptorPoolCreateInfo::default()
            .max_sets(1)
            .pool_sizes(&sizes);
        res.pool = unsafe { d.create_descriptor_pool(&dpi, None) }
            .map_err(vk_err("creating the descriptor pool"))?;
        let dsai = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(res.pool)
            .set_layouts(&layouts);
        let set = unsafe { d.allocate_descriptor_sets(&dsai) }
            .map_err(vk_err("allocating the descriptor set"))?[0];
        let infos: Vec<[vk::DescriptorBufferInfo; 1]> = (0..buffers.len())
            .map(|i| {
                [vk::DescriptorBufferInfo::default()
                    .buffer(res.buffers[shared(i).unwrap_or(i)])
                    .offset(0)
                    .range(vk::WHOLE_SIZE)]
            })
            .collect();
        let writes: Vec<vk::WriteDescriptorSet> = infos
            .iter()
            .enumerate()
            .map(|(i, info)| {
                vk::WriteDescriptorSet::default()
                    .dst_set(set)
                    .dst_binding(i as u32)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .buffer_info(info)
            })
            .collect();
        unsafe { d.update_descriptor_sets(&writes, &[]) };
        let cpci = vk::CommandPoolCreateInfo::default().queue_family_index(self.family);
        res.commands = unsafe { d.create_command_pool(&cpci, None) }
            .map_err(vk_err("creating the command pool"))?;
        let cbai = vk::CommandBufferAllocateInfo::default()
            .command_pool(res.commands)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        let cb = unsafe { d.allocate_command_buffers(&cbai) }
            .map_err(vk_err("allocating a command buffer"))?[0];
        let begin = vk::CommandBufferBeginInfo::default()
            .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
        unsafe {
            d.begin_command_buffer(cb, &begin)
                .map_err(vk_err("recording commands"))?;
            d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, res.pipeline);
            d.cmd_bind_descriptor_sets(
                cb,
                vk::PipelineBindPoint::COMPUTE,
                res.layout,
                0,
                &[set],
                &[],
            );
            d.cmd_dispatch(cb, groups[0], groups[1], 1);
            // Shader writes made visible to the host's reads of the mapped memory.
            let barrier = vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::SHADER_WRITE)
                .dst_access_mask(vk::AccessFlags::HOST_READ);
            d.cmd_pipeline_barrier(
                cb,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &[barrier],
                &[],
                &[],
            );
            d.end_command_buffer(cb)
                .map_err(vk_err("recording commands"))?;
        }
        let fci = vk::FenceCreateInfo::default();
        res.fence = unsafe { d.create_fence(&fci, None) }.map_err(vk_err("creating a fence"))?;
        let cbs = [cb];
        let submit = [vk::SubmitInfo::default().command_buffers(&cbs)];
        unsafe { d.queue_submit(self.queue, &submit, res.fence) }
            .map_err(vk_err("submitting the dispatch"))?;
        unsafe { d.wait_for_fences(&[res.fence], true, DISPATCH_TIMEOUT_NS) }.map_err(|r| {
            VulkanError(format!(
                "Vulkan: the dispatch did not finish ({r}; limit {} s)",
                DISPATCH_TIMEOUT_NS / 1_000_000_000
            ))
        })?;
        for (b, &ptr) in buffers.iter_mut().zip(&res.mapped) {
            unsafe { std::ptr::copy_nonoverlapping(ptr as *const u32, b.as_mut_ptr(), b.len()) };
        }
        Ok(())
    }
}

/// What one run created, destroyed when it ends (also on an error part way).
#[derive(Default)]
struct Resources {
    buffers: Vec<vk::Buffer>,
    memory: Vec<vk::DeviceMemory>,
    mapped: Vec<*mut u32>,
    module: vk::ShaderModule,
    set_layout: vk::DescriptorSetLayout,
    layout: vk::PipelineLayout,
    pipeline: vk::Pipeline,
    pool: vk::DescriptorPool,
    commands: vk::CommandPool,
    fence: vk::Fence,
}

impl Resources {
    fn destroy(&mut self, d: &ash::Device) {
        // SAFETY: the handles came from `d`; null handles are ignored by Vulkan, and the
        // queue is idle (the fence was waited for, or nothing was submitted).
        unsafe {
            let _ = d.device_wait_idle();
            d.destroy_fence(self.fence, None);
            d.destroy_command_pool(self.commands, None);
            d.destroy_descriptor_pool(self.pool, None);
            d.destroy_pipeline(self.pipeline, None);
            d.destroy_pipeline_layout(self.layout, None);
            d.destroy_descriptor_set_layout(self.set_layout, None);
            d.destroy_shader_module(self.module, None);
            for &b in &self.buffers {
                d.destroy_buffer(b, None);
            }
            for &m in &self.memory {
                d.free_memory(m, None);
            }
        }
    }
}

fn destroy_instance(
    instance: &ash::Instance,
    debug: &Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
) {
    // SAFETY: nothing made from the instance is alive any more.
    unsafe {
        if let Some((du, m)) = debug {
            du.destroy_debug_utils_messenger(*m, None);
        }
        instance.destroy_instance(None);
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: every run destroyed its resources; the device goes before the instance.
        unsafe {
            let _ = self.device.device_wait_idle();
            self.device.destroy_device(None);
        }
        destroy_instance(&self.instance, &self.debug);
    }
}

// SAFETY: Vulkan handles may be used from any thread; runs are serialised by `lock`.
unsafe impl Send for Device {}
unsafe impl Sync for Device {}
