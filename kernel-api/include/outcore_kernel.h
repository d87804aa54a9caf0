/*
 * outcore_kernel.h: the outcore kernel ABI for plugins written in C (or C++).
 *
 * This header mirrors kernel-api/src/abi.rs, which is the definition; kernel-api/README.md
 * explains what each entry point does. Every struct has the fields of its #[repr(C)]
 * counterpart in the same order with the same types, and every constant has the same value.
 * tests/tests/c_abi.rs checks that sizes, alignments, field offsets and constants agree
 * with the Rust definitions (through tests/fixtures/c-plugin/layout_check.c) and runs a
 * plugin written against this header (tests/fixtures/c-plugin/double.c). Any change to
 * abi.rs must be made here too: a plugin built from a stale header carries a layout hash the
 * host refuses.
 *
 * Rules the types alone do not say:
 * - All six function pointers of the root must be set (Rust calls them without a null
 *   check); a kernel without static data still implements queue_filter, and one with a
 *   single destination per port still implements post_filter.
 * - Entry points are called from many threads at once (one state serves every processor
 *   thread), except execute of a kernel declaring OUTCORE_FLAG_SERIAL.
 * - Strings (config_json, application_json, parameters_json, name, the WGSL source, a result's
 *   name) are UTF-8 with a length and no NUL terminator. Port and counter names are
 *   NUL-padded in their fixed arrays instead.
 * - Counters (OutcoreKernelInfo.counters) are counted by the host from the items it moves;
 *   a kernel only declares them. Counter names are 1..31 bytes and unique within the kernel;
 *   a rule naming a port names one the kernel declares.
 * - Results: finish hands named byte strings to results->put. A result's name is 1..31
 *   bytes and unique in the run (over every kernel); the host copies the bytes during the
 *   call, so the kernel may free or reuse them as soon as put returns. finish is also called
 *   after a cancelled run.
 * - Nothing allocated on one side is freed on the other. Memory init hands out (the state,
 *   the WGSL source, the parameter words) stays valid until drop_state. drop_state is not
 *   called when init fails, so a failing init frees what it allocated.
 * - Errors: write a UTF-8 message into the ErrorBuf (at most cap bytes, setting len) and
 *   return OUTCORE_STATUS_ERROR. Do not let a C++ exception or a longjmp cross the ABI.
 */
#ifndef OUTCORE_KERNEL_H
#define OUTCORE_KERNEL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Version of this ABI. A host refuses a plugin whose root carries another version. */
#define OUTCORE_ABI_VERSION 7u

/* Hash of the size, alignment and field offsets of every ABI struct, as abi.rs computes it
 * (LAYOUT_HASH) on a 64-bit target. The host refuses a plugin with another hash. */
#define OUTCORE_LAYOUT_HASH UINT64_C(0xf771e33182c4b328)

/* Name of the one symbol a plugin exports: const OutcoreKernelRoot *outcore_kernel_root(void). */
#define OUTCORE_ROOT_SYMBOL "outcore_kernel_root"

/* Chunk id a queue filter returns for an item that needs no static data. */
#define OUTCORE_NO_STATIC_DATA UINT32_C(0xFFFFFFFF)

/* Destination a post filter returns for an output item that is to be dropped. */
#define OUTCORE_DISCARD UINT32_C(0xFFFFFFFF)

/* Most output ports a kernel may declare. */
#define OUTCORE_MAX_PORTS 8

/* Bytes of a port name, NUL-padded UTF-8 (so at most 31 bytes of name). */
#define OUTCORE_PORT_NAME_LEN 32

/* Most counters a kernel may declare. */
#define OUTCORE_MAX_COUNTERS 4

/* Bytes of a counter or result name, NUL-padded UTF-8 (so at most 31 bytes of name). */
#define OUTCORE_COUNTER_NAME_LEN 32

/* OutcoreCounterInfo.rule: the counter is the kernel's input items. */
#define OUTCORE_COUNT_INPUT_ITEMS 0u
/* OutcoreCounterInfo.rule: the counter is the items the kernel emitted on port `port`. */
#define OUTCORE_COUNT_PORT_ITEMS 1u
/* OutcoreCounterInfo.rule: the counter is the kernel's input items less those it emitted on
 * port `port` (e.g. rays traced: rays taken in, less those sent on to the next chunk). */
#define OUTCORE_COUNT_INPUT_LESS_PORT 2u

/* OutcoreDataRef.location: the bytes are in host RAM. */
#define OUTCORE_LOCATION_CPU 0u
/* OutcoreDataRef.location: the bytes are in a GPU's memory (device names which). */
#define OUTCORE_LOCATION_GPU 1u

/* Entry-point status: success. */
#define OUTCORE_STATUS_OK 0
/* Entry-point status: the kernel returned an error; the message is in the ErrorBuf. */
#define OUTCORE_STATUS_ERROR 1
/* Entry-point status: the kernel panicked; the message is in the ErrorBuf. */
#define OUTCORE_STATUS_PANIC 2

/* OutcoreKernelInfo.processors bit: the kernel has a CPU implementation. */
#define OUTCORE_PROCESSOR_CPU 1u
/* OutcoreKernelInfo.processors bit: the kernel has a GPU implementation. */
#define OUTCORE_PROCESSOR_GPU 2u

/* OutcoreKernelInfo.preferred: no preference. */
#define OUTCORE_PREFER_NONE 0u
/* OutcoreKernelInfo.preferred: prefers CPUs. */
#define OUTCORE_PREFER_CPU 1u
/* OutcoreKernelInfo.preferred: prefers GPUs. */
#define OUTCORE_PREFER_GPU 2u

/* OutcoreKernelInfo.flags bit: the kernel is a source; the host gives it empty "pump" tasks. */
#define OUTCORE_FLAG_SOURCE 1u
/* OutcoreKernelInfo.flags bit: at most one task of this kernel may execute at a time. */
#define OUTCORE_FLAG_SERIAL 2u

/* OutcoreOutputWriter.source_state: pump me again when there is room (the default). */
#define OUTCORE_SOURCE_MORE 0u
/* OutcoreOutputWriter.source_state: I will emit nothing more unprompted. */
#define OUTCORE_SOURCE_DONE 1u
/* OutcoreOutputWriter.source_state: do not pump me until I have received input. */
#define OUTCORE_SOURCE_WAIT 2u

/* A (pointer, location, size) descriptor of bytes owned by the caller. (DataRef) */
typedef struct OutcoreDataRef {
    /* First byte. Host buffers are 16-byte aligned. Null when size is 0. */
    const uint8_t *ptr;
    /* OUTCORE_LOCATION_CPU or OUTCORE_LOCATION_GPU. */
    uint32_t location;
    /* Device index when location is OUTCORE_LOCATION_GPU, else 0. */
    uint32_t device;
    /* Length in bytes. */
    uint64_t size;
} OutcoreDataRef;

/* A caller-owned byte buffer the callee writes a UTF-8 message into, truncated to cap.
 * (ErrorBuf) */
typedef struct OutcoreErrorBuf {
    /* Start of the buffer. */
    uint8_t *ptr;
    /* Capacity in bytes. */
    uint64_t cap;
    /* Bytes written (set by the callee). */
    uint64_t len;
} OutcoreErrorBuf;

/* One output port as declared by init. (PortInfo) */
typedef struct OutcorePortInfo {
    /* NUL-padded UTF-8 name, unique within the kernel. */
    uint8_t name[OUTCORE_PORT_NAME_LEN];
    /* Size in bytes of one item on this port (not 0). */
    uint32_t item_size;
    /* 1 where max_per_input holds, 0 where the kernel declares no bound. */
    uint32_t bounded;
    /* Where bounded: the most items one input item may make on this port (0: only pump
     * tasks emit on it). The host fails a CPU task that makes more, and warns of a cycle in
     * the pipeline through a port of more than one per input, or of none declared. */
    uint32_t max_per_input;
} OutcorePortInfo;

/* A kernel's GPU implementation, declared by init (all zero without OUTCORE_PROCESSOR_GPU).
 * The WGSL convention is in kernel-api/README.md. (GpuProgram) */
typedef struct OutcoreGpuProgram {
    /* WGSL source of the kernel body (UTF-8, not NUL-terminated), or null. */
    const uint8_t *wgsl;
    /* Length of wgsl. */
    uint64_t wgsl_len;
    /* Constant parameter words bound as `params` (null when there are none). */
    const uint32_t *params;
    /* Number of words in params. */
    uint64_t params_len;
    /* Per port: the most items one input item may emit on it. */
    uint32_t max_outputs[OUTCORE_MAX_PORTS];
    /* Invocations per workgroup (one invocation per input item). */
    uint32_t workgroup_size;
    /* Reserved, zero. */
    uint32_t reserved;
} OutcoreGpuProgram;

/* A named counter, declared by init: the host counts it from the items it moves, on every
 * processor kind, and reports it under the kernel's statistics and summed by name over all
 * kernels. (CounterInfo) */
typedef struct OutcoreCounterInfo {
    /* NUL-padded UTF-8 name, unique within the kernel. */
    uint8_t name[OUTCORE_COUNTER_NAME_LEN];
    /* OUTCORE_COUNT_INPUT_ITEMS, OUTCORE_COUNT_PORT_ITEMS or OUTCORE_COUNT_INPUT_LESS_PORT. */
    uint32_t rule;
    /* The port the rule names (0 when it names none). */
    uint32_t port;
} OutcoreCounterInfo;

/* What init declares about the kernel. The host zeroes it before calling init. (KernelInfo) */
typedef struct OutcoreKernelInfo {
    /* Size in bytes of one input item (0 for a pure source). */
    uint32_t input_item_size;
    /* Number of valid entries in ports. */
    uint32_t port_count;
    /* Output ports, in index order. */
    OutcorePortInfo ports[OUTCORE_MAX_PORTS];
    /* Bit set of OUTCORE_PROCESSOR_CPU, OUTCORE_PROCESSOR_GPU. */
    uint32_t processors;
    /* One of OUTCORE_PREFER_NONE, OUTCORE_PREFER_CPU, OUTCORE_PREFER_GPU. */
    uint32_t preferred;
    /* Smallest batch that runs efficiently on a CPU (0 is taken as 1). */
    uint32_t min_batch_cpu;
    /* Smallest batch that runs efficiently on a GPU (0 is taken as 1). */
    uint32_t min_batch_gpu;
    /* Largest batch handed to one CPU task (0 = no limit). */
    uint32_t max_batch_cpu;
    /* Largest batch handed to one GPU task (0 = no limit). */
    uint32_t max_batch_gpu;
    /* Bit set of OUTCORE_FLAG_SOURCE, OUTCORE_FLAG_SERIAL. */
    uint32_t flags;
    /* Reserved, zero. */
    uint32_t reserved;
    /* Bytes of host RAM the kernel itself holds for the run, beyond what the runtime manages. */
    uint64_t host_memory_bytes;
    /* The GPU implementation (all zero without OUTCORE_PROCESSOR_GPU). */
    OutcoreGpuProgram gpu;
    /* Number of valid entries in counters (at most OUTCORE_MAX_COUNTERS). */
    uint32_t counter_count;
    /* Reserved, zero. */
    uint32_t reserved_counters;
    /* Declared counters, in order. */
    OutcoreCounterInfo counters[OUTCORE_MAX_COUNTERS];
} OutcoreKernelInfo;

/* What out_of_core asks the host to change for a run whose static data is larger than its
 * RAM cache: one pipeline parameter raised (e.g. the work a source keeps in flight, so that
 * each chunk read serves more items), and what the raise costs. The host raises it, and lets
 * queues spill to disk, where every kernel's ask fits the run's memory and disk; it then
 * passes the raised value to every kernel's init in the pipeline's parameters.
 * (OutOfCoreInfo) */
typedef struct OutcoreOutOfCoreInfo {
    /* NUL-padded UTF-8 name of the pipeline parameter to raise; all zero: the kernel asks
     * for nothing. */
    uint8_t parameter[OUTCORE_COUNTER_NAME_LEN];
    /* The value to raise it to. */
    uint64_t value;
    /* Bytes of host RAM the kernel will declare in init with the raised value. */
    uint64_t host_memory_bytes;
    /* Bytes of disk the spilled queues may take per unit of value. */
    uint64_t spill_bytes_per_unit;
} OutcoreOutOfCoreInfo;

/* Arguments of init. (InitArgs) */
typedef struct OutcoreInitArgs {
    /* The kernel's `config` object from the pipeline JSON, serialized ("{}" when absent). */
    const uint8_t *config_json;
    /* Length of config_json. */
    uint64_t config_len;
    /* The static-data manifest's `application` object, serialized ("null" when none). */
    const uint8_t *application_json;
    /* Length of application_json. */
    uint64_t application_len;
    /* The kernel's name in the pipeline. */
    const uint8_t *name;
    /* Length of name. */
    uint64_t name_len;
    /* The pipeline's `parameters` object, serialized ("{}" when there is none): the
     * settings every kernel of the pipeline shares (a seed, a sample count). */
    const uint8_t *parameters_json;
    /* Length of parameters_json. */
    uint64_t parameters_len;
} OutcoreInitArgs;

/* One task handed to execute. (TaskDesc) */
typedef struct OutcoreTaskDesc {
    /* Unique id of the task within the run. */
    uint64_t task_id;
    /* 0 = CPU, 1 = GPU. */
    uint32_t processor_kind;
    /* Index of the processor among those of its kind. */
    uint32_t processor_index;
    /* The queue's chunk id, or OUTCORE_NO_STATIC_DATA. */
    uint32_t chunk;
    /* 1 when this is an empty "pump" task given to a source kernel, else 0. */
    uint32_t pump;
    /* The input items, packed, item_count * input_item_size bytes. */
    OutcoreDataRef items;
    /* Number of input items. */
    uint64_t item_count;
    /* The resident static chunk's payload (empty for OUTCORE_NO_STATIC_DATA). */
    OutcoreDataRef static_data;
} OutcoreTaskDesc;

/* Reserves room for count more items on port; returns where to write them
 * (count * item_size bytes), or null if the port is unknown or memory ran out. The pointer
 * is valid until the next reserve or unreserve call on the same port. */
typedef uint8_t *(*OutcoreReserveFn)(void *ctx, uint32_t port, uint64_t count);

/* Gives back the last count items of the latest reserve on port, unwritten: the host drops
 * them. Returns OUTCORE_STATUS_OK, or OUTCORE_STATUS_ERROR when the port is unknown or count
 * exceeds what that reserve returned. */
typedef int32_t (*OutcoreUnreserveFn)(void *ctx, uint32_t port, uint64_t count);

/* Host-provided output sink handed to execute. (OutputWriter) */
typedef struct OutcoreOutputWriter {
    /* Opaque host context, passed back to reserve and unreserve. */
    void *ctx;
    /* See OutcoreReserveFn. */
    OutcoreReserveFn reserve;
    /* See OutcoreUnreserveFn. */
    OutcoreUnreserveFn unreserve;
    /* Set by a source kernel after a pump: OUTCORE_SOURCE_MORE (the default),
     * OUTCORE_SOURCE_DONE or OUTCORE_SOURCE_WAIT. */
    uint32_t source_state;
    /* Reserved, zero. */
    uint32_t reserved;
    /* Work units the kernel has completed so far, for progress display. */
    uint64_t progress_done;
    /* Total work units, 0 when the kernel reports no progress. */
    uint64_t progress_total;
} OutcoreOutputWriter;

/* init: reads args, fills *info, sets *state. (InitFn) */
typedef int32_t (*OutcoreInitFn)(const OutcoreInitArgs *args, OutcoreKernelInfo *info,
                                 void **state, OutcoreErrorBuf *err);

/* queue_filter: writes one chunk id (or OUTCORE_NO_STATIC_DATA) per item; items holds count
 * packed input items. (QueueFilterFn) */
typedef int32_t (*OutcoreQueueFilterFn)(void *state, const OutcoreDataRef *items,
                                        uint64_t count, uint32_t *chunk_ids,
                                        OutcoreErrorBuf *err);

/* execute: processes one task, writing outputs through out. (ExecuteFn) */
typedef int32_t (*OutcoreExecuteFn)(void *state, const OutcoreTaskDesc *task,
                                    OutcoreOutputWriter *out, OutcoreErrorBuf *err);

/* post_filter: writes, per output item of port, the index of its destination among that
 * port's edge targets, or OUTCORE_DISCARD (items holds count packed items of that port);
 * called only for ports with at least one edge target. Writing 0 everywhere sends every
 * item to the first target, the Rust trait's default. (PostFilterFn) */
typedef int32_t (*OutcorePostFilterFn)(void *state, uint32_t port, const OutcoreDataRef *items,
                                       uint64_t count, uint32_t *destinations,
                                       OutcoreErrorBuf *err);

/* Copies data_len bytes at data as the result called name (UTF-8, name_len bytes, 1 to
 * OUTCORE_COUNTER_NAME_LEN - 1). Returns OUTCORE_STATUS_OK, or OUTCORE_STATUS_ERROR for a bad
 * or repeated name or when memory ran out. The host copies the bytes before it returns. */
typedef int32_t (*OutcorePutResultFn)(void *ctx, const uint8_t *name, uint64_t name_len,
                                      const uint8_t *data, uint64_t data_len);

/* Host-provided sink for a kernel's results, handed to finish: named byte strings (an image,
 * a table) that the host copies and hands to whoever ran the pipeline. (ResultWriter) */
typedef struct OutcoreResultWriter {
    /* Opaque host context, passed back to put. */
    void *ctx;
    /* See OutcorePutResultFn. */
    OutcorePutResultFn put;
} OutcoreResultWriter;

/* finish: once the run ends (or is cancelled), writes a JSON report (possibly empty: len 0)
 * into report and hands any results to results->put; a report longer than report->cap is an
 * error. (FinishFn) */
typedef int32_t (*OutcoreFinishFn)(void *state, OutcoreErrorBuf *report,
                                   OutcoreResultWriter *results, OutcoreErrorBuf *err);

/* drop_state: frees what init allocated. (DropFn) */
typedef void (*OutcoreDropFn)(void *state);

/* out_of_core: called before init, with the arguments init will get, only where the
 * pipeline's static data is larger than its RAM cache. The host zeroes info; the kernel fills
 * it to ask for a raise (OutcoreOutOfCoreInfo), or leaves its parameter empty, writing into
 * why why it asks for nothing where it has a setting it could have asked to raise (the host
 * logs it). A kernel with nothing to change returns OUTCORE_STATUS_OK and writes nothing.
 * (OutOfCoreFn) */
typedef int32_t (*OutcoreOutOfCoreFn)(const OutcoreInitArgs *args, OutcoreOutOfCoreInfo *info,
                                      OutcoreErrorBuf *why, OutcoreErrorBuf *err);

/* The root a plugin exports through OUTCORE_ROOT_SYMBOL. (KernelRoot) */
typedef struct OutcoreKernelRoot {
    /* OUTCORE_ABI_VERSION. Frozen at offset 0 forever. */
    uint32_t abi_version;
    /* Reserved, zero. Frozen at offset 4. */
    uint32_t reserved;
    /* OUTCORE_LAYOUT_HASH. Frozen at offset 8 forever. */
    uint64_t layout_hash;
    OutcoreInitFn init;
    OutcoreQueueFilterFn queue_filter;
    OutcoreExecuteFn execute;
    OutcorePostFilterFn post_filter;
    OutcoreFinishFn finish;
    OutcoreDropFn drop_state;
    OutcoreOutOfCoreFn out_of_core;
} OutcoreKernelRoot;

/* Signature of the exported root symbol. (RootFn) */
typedef const OutcoreKernelRoot *(*OutcoreRootFn)(void);

/* Marks the root function for export from the shared library. */
#if defined(_WIN32)
#define OUTCORE_EXPORT __declspec(dllexport)
#elif defined(__GNUC__) || defined(__clang__)
#define OUTCORE_EXPORT __attribute__((visibility("default")))
#else
#define OUTCORE_EXPORT
#endif

/* The one symbol a plugin defines: returns a pointer to a static root. */
OUTCORE_EXPORT const OutcoreKernelRoot *outcore_kernel_root(void);

/* OUTCORE_LAYOUT_HASH is the 64-bit targets' value (the hash covers pointer sizes); the
 * checks below fail to compile where this compiler lays the structs out otherwise. */
#if UINTPTR_MAX != 0xFFFFFFFFFFFFFFFFu
#error "outcore_kernel.h: OUTCORE_LAYOUT_HASH is given for 64-bit targets only"
#endif
#define OUTCORE_ASSERT_SIZE_(name, type, size) \
    typedef char outcore_size_check_##name[(sizeof(type) == (size)) ? 1 : -1]
OUTCORE_ASSERT_SIZE_(data_ref, OutcoreDataRef, 24);
OUTCORE_ASSERT_SIZE_(error_buf, OutcoreErrorBuf, 24);
OUTCORE_ASSERT_SIZE_(port_info, OutcorePortInfo, 44);
OUTCORE_ASSERT_SIZE_(gpu_program, OutcoreGpuProgram, 72);
OUTCORE_ASSERT_SIZE_(kernel_info, OutcoreKernelInfo, 640);
OUTCORE_ASSERT_SIZE_(counter_info, OutcoreCounterInfo, 40);
OUTCORE_ASSERT_SIZE_(out_of_core_info, OutcoreOutOfCoreInfo, 56);
OUTCORE_ASSERT_SIZE_(init_args, OutcoreInitArgs, 64);
OUTCORE_ASSERT_SIZE_(result_writer, OutcoreResultWriter, 16);
OUTCORE_ASSERT_SIZE_(task_desc, OutcoreTaskDesc, 80);
OUTCORE_ASSERT_SIZE_(output_writer, OutcoreOutputWriter, 48);
OUTCORE_ASSERT_SIZE_(kernel_root, OutcoreKernelRoot, 72);
#undef OUTCORE_ASSERT_SIZE_

#ifdef __cplusplus
}
#endif

#endif /* OUTCORE_KERNEL_H */
