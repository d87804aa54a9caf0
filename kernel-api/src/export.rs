//! The [`export_kernel!`](crate::export_kernel) macro and the generic `extern "C"` shims it
//! instantiates: each shim turns raw descriptors into safe views, calls the [`Kernel`] method
//! inside `catch_unwind`, and turns an `Err` or a panic into a status code plus a message.

use crate::abi::*;
use crate::kernel::{InitContext, Items, Kernel, Outputs, ProcessorKind, Results, Task};
use crate::out_of_core::OutOfCore;
use core::ffi::c_void;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Registers a [`Kernel`] type as this plugin's kernel: exports [`ROOT_SYMBOL`]. Write it
/// once, at the bottom of the plugin's `lib.rs`: `export_kernel!(MyKernel);` (a complete
/// plugin is in `kernel-api/README.md`).
#[macro_export]
macro_rules! export_kernel {
    ($kernel:ty) => {
        #[doc(hidden)]
        #[no_mangle]
        pub extern "C" fn outcore_kernel_root() -> *const $crate::abi::KernelRoot {
            static ROOT: $crate::abi::KernelRoot = $crate::__private::root::<$kernel>();
            &ROOT
        }
    };
}

/// Implementation details of [`export_kernel!`](crate::export_kernel); not a public API.
#[doc(hidden)]
pub mod __private {
    use super::*;

    /// The kernel value plus what the shims need to know about its ports.
    pub struct Hosted<K> {
        kernel: K,
        /// Keeps the GPU program's source and parameters alive for the host's pointers.
        _spec: crate::kernel::KernelSpec,
        input_item_size: usize,
        port_sizes: Vec<u32>,
    }

    /// The root for kernel type `K`.
    pub const fn root<K: Kernel>() -> KernelRoot {
        KernelRoot {
            abi_version: ABI_VERSION,
            reserved: 0,
            layout_hash: LAYOUT_HASH,
            init: init::<K>,
            queue_filter: queue_filter::<K>,
            execute: execute::<K>,
            post_filter: post_filter::<K>,
            finish: finish::<K>,
            drop_state: drop_state::<K>,
            out_of_core: out_of_core::<K>,
        }
    }

    /// Writes `msg` into `buf`, truncated at a character boundary.
    ///
    /// # Safety
    /// `buf` is null or points to a valid [`ErrorBuf`] whose `ptr` has `cap` writable bytes.
    pub unsafe fn write_message(buf: *mut ErrorBuf, msg: &str) {
        let Some(buf) = buf.as_mut() else { return };
        if buf.ptr.is_null() {
            return;
        }
        let mut n = msg.len().min(buf.cap as usize);
        while !msg.is_char_boundary(n) {
            n -= 1;
        }
        core::ptr::copy_nonoverlapping(msg.as_ptr(), buf.ptr, n);
        buf.len = n as u64;
    }

    fn panic_message(payload: Box<dyn std::any::Any + Send>) -> String {
        if let Some(s) = payload.downcast_ref::<&str>() {
            (*s).to_owned()
        } else if let Some(s) = payload.downcast_ref::<String>() {
            s.clone()
        } else {
            "panic with a non-string payload".to_owned()
        }
    }

    /// Runs `f`, mapping `Err` to [`STATUS_ERROR`] and a panic to [`STATUS_PANIC`].
    unsafe fn guarded(err: *mut ErrorBuf, f: impl FnOnce() -> Result<(), String>) -> i32 {
        match catch_unwind(AssertUnwindSafe(f)) {
            Ok(Ok(())) => STATUS_OK,
            Ok(Err(msg)) => {
                write_message(err, &msg);
                STATUS_ERROR
            }
            Err(payload) => {
                write_message(err, &format!("panicked: {}", panic_message(payload)));
                STATUS_PANIC
            }
        }
    }

    unsafe fn bytes<'a>(ptr: *const u8, len: u64) -> &'a [u8] {
        if ptr.is_null() || len == 0 {
            &[]
        } else {
            core::slice::from_raw_parts(ptr, len as usize)
        }
    }

    unsafe fn text<'a>(ptr: *const u8, len: u64) -> Result<&'a str, String> {
        core::str::from_utf8(bytes(ptr, len)).map_err(|e| format!("argument is not UTF-8: {e}"))
    }

    unsafe fn data<'a>(r: &DataRef) -> Result<&'a [u8], String> {
        if r.size != 0 && r.location != LOCATION_CPU {
            return Err("the CPU implementation was handed GPU-resident data".to_owned());
        }
        Ok(bytes(r.ptr, r.size))
    }

    unsafe fn context<'a>(args: &'a InitArgs) -> Result<InitContext<'a>, String> {
        Ok(InitContext {
            name: text(args.name, args.name_len)?,
            config_json: text(args.config_json, args.config_len)?,
            application_json: text(args.application_json, args.application_len)?,
            parameters_json: text(args.parameters_json, args.parameters_len)?,
        })
    }

    unsafe extern "C" fn out_of_core<K: Kernel>(
        args: *const InitArgs,
        info: *mut OutOfCoreInfo,
        why: *mut ErrorBuf,
        err: *mut ErrorBuf,
    ) -> i32 {
        guarded(err, || {
            match K::out_of_core(&context(&*args)?)? {
                OutOfCore::Nothing => {}
                OutOfCore::Keep(reason) => write_message(why, &reason),
                OutOfCore::Raise(raise) => *info = raise.to_info()?,
            }
            Ok(())
        })
    }

    unsafe extern "C" fn init<K: Kernel>(
        args: *const InitArgs,
        info: *mut KernelInfo,
        state: *mut *mut c_void,
        err: *mut ErrorBuf,
    ) -> i32 {
        guarded(err, || {
            let ctx = context(&*args)?;
            let (kernel, spec) = K::init(&ctx)?;
            *info = spec.to_info()?;
            let hosted = Hosted {
                kernel,
                input_item_size: spec.input_item_size as usize,
                port_sizes: spec.ports.iter().map(|p| p.item_size).collect(),
                _spec: spec,
            };
            *state = Box::into_raw(Box::new(hosted)).cast();
            Ok(())
        })
    }

    unsafe extern "C" fn queue_filter<K: Kernel>(
        state: *mut c_void,
        items: *const DataRef,
        count: u64,
        chunk_ids: *mut u32,
        err: *mut ErrorBuf,
    ) -> i32 {
        guarded(err, || {
            let hosted = &*state.cast::<Hosted<K>>();
            let items = Items::new(data(&*items)?, hosted.input_item_size);
            let out = core::slice::from_raw_parts_mut(chunk_ids, count as usize);
            hosted.kernel.queue_filter(items, out)
        })
    }

    unsafe extern "C" fn execute<K: Kernel>(
        state: *mut c_void,
        task: *const TaskDesc,
        out: *mut OutputWriter,
        err: *mut ErrorBuf,
    ) -> i32 {
        guarded(err, || {
            let hosted = &*state.cast::<Hosted<K>>();
            let desc = &*task;
            let task = Task {
                id: desc.task_id,
                processor: if desc.processor_kind == 0 {
                    ProcessorKind::Cpu
                } else {
                    ProcessorKind::Gpu
                },
                processor_index: desc.processor_index,
                chunk: (desc.chunk != NO_STATIC_DATA).then_some(desc.chunk),
                pump: desc.pump != 0,
                items: Items::new(data(&desc.items)?, hosted.input_item_size),
                static_data: data(&desc.static_data)?,
            };
            let mut outputs = Outputs::new(&mut *out, &hosted.port_sizes, desc.item_count as usize);
            hosted.kernel.execute(&task, &mut outputs)?;
            outputs.flush()
        })
    }

    unsafe extern "C" fn post_filter<K: Kernel>(
        state: *mut c_void,
        port: u32,
        items: *const DataRef,
        count: u64,
        destinations: *mut u32,
        err: *mut ErrorBuf,
    ) -> i32 {
        guarded(err, || {
            let hosted = &*state.cast::<Hosted<K>>();
            let size = *hosted
                .port_sizes
                .get(port as usize)
                .ok_or_else(|| format!("post filter called for undeclared port {port}"))?;
            let items = Items::new(data(&*items)?, size as usize);
            let out = core::slice::from_raw_parts_mut(destinations, count as usize);
            hosted.kernel.post_filter(port as usize, items, out)
        })
    }

    unsafe extern "C" fn finish<K: Kernel>(
        state: *mut c_void,
        report: *mut ErrorBuf,
        results: *mut ResultWriter,
        err: *mut ErrorBuf,
    ) -> i32 {
        guarded(err, || {
            let hosted = &*state.cast::<Hosted<K>>();
            let mut results = Results::new(&mut *results);
            if let Some(text) = hosted.kernel.finish(&mut results)? {
                if text.len() as u64 > (*report).cap {
                    return Err(format!(
                        "report of {} bytes exceeds the host's {} bytes",
                        text.len(),
                        (*report).cap
                    ));
                }
                write_message(report, &text);
            }
            Ok(())
        })
    }

    unsafe extern "C" fn drop_state<K: Kernel>(state: *mut c_void) {
        if !state.is_null() {
            // A panicking Drop must not unwind into the host either.
            let _ = catch_unwind(AssertUnwindSafe(|| {
                drop(Box::from_raw(state.cast::<Hosted<K>>()));
            }));
        }
    }
}
