//! Tests of the kernel-side API: specs, outputs and results.

use super::*;
use core::ffi::c_void;

/// A host sink that appends every reservation to one byte vector per port (8-byte
/// items), filled with a marker byte so that unwritten room would show.
struct Host {
    ports: Vec<Vec<u8>>,
    /// Items of the latest reservation per port.
    last: Vec<usize>,
    reserves: usize,
}

unsafe extern "C" fn reserve(ctx: *mut c_void, port: u32, count: u64) -> *mut u8 {
    // SAFETY: ctx is the Host the test passes.
    let host = unsafe { &mut *ctx.cast::<Host>() };
    host.reserves += 1;
    host.last[port as usize] = count as usize;
    let buf = &mut host.ports[port as usize];
    let start = buf.len();
    buf.resize(start + count as usize * 8, 0xEE);
    buf[start..].as_mut_ptr()
}

unsafe extern "C" fn unreserve(ctx: *mut c_void, port: u32, count: u64) -> i32 {
    // SAFETY: as above.
    let host = unsafe { &mut *ctx.cast::<Host>() };
    let last = &mut host.last[port as usize];
    if count as usize > *last {
        return abi::STATUS_ERROR;
    }
    *last -= count as usize;
    let buf = &mut host.ports[port as usize];
    buf.truncate(buf.len() - count as usize * 8);
    abi::STATUS_OK
}

fn writer(host: &mut Host) -> OutputWriter {
    OutputWriter {
        ctx: (host as *mut Host).cast(),
        reserve,
        unreserve,
        source_state: 0,
        reserved: 0,
        progress_done: 0,
        progress_total: 0,
    }
}

fn items(bytes: &[u8]) -> Vec<u64> {
    bytes
        .chunks_exact(8)
        .map(|c| u64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn pushed_and_extended_items_reach_the_host_in_order() {
    let mut host = Host {
        ports: vec![Vec::new(), Vec::new()],
        last: vec![0; 2],
        reserves: 0,
    };
    let mut writer = writer(&mut host);
    let sizes = [8u32, 8];
    let mut out = Outputs::new(&mut writer, &sizes, 100);
    // More than one window's worth (16 KiB = 2048 items), then a slice, then more.
    for v in 0..3000u64 {
        out.push(0, &v).unwrap();
    }
    out.extend(0, &(3000..3100u64).collect::<Vec<_>>()).unwrap();
    for v in 3100..3200u64 {
        out.push(0, &v).unwrap();
    }
    out.push(1, &7u64).unwrap();
    assert!(
        out.push(0, &1u32).is_err(),
        "a 4-byte item on an 8-byte port"
    );
    assert!(out.push(2, &1u64).is_err(), "an undeclared port");
    out.flush().unwrap();
    drop(out);
    assert_eq!(items(&host.ports[0]), (0..3200u64).collect::<Vec<_>>());
    assert_eq!(items(&host.ports[1]), [7]);
    // Port 0: a first window of 100 items, two of 2048, the slice, one more window;
    // port 1: one window. Not one reservation per item.
    assert_eq!(host.reserves, 6);
}

#[test]
fn a_task_that_stops_early_leaves_no_unwritten_room_with_the_host() {
    let mut host = Host {
        ports: vec![Vec::new()],
        last: vec![0],
        reserves: 0,
    };
    let mut writer = writer(&mut host);
    let sizes = [8u32];
    let mut out = Outputs::new(&mut writer, &sizes, 4096);
    for v in 0..10u64 {
        out.push(0, &v).unwrap();
    }
    // No flush: the kernel returned an error or panicked.
    drop(out);
    assert_eq!(items(&host.ports[0]), (0..10u64).collect::<Vec<_>>());
}

#[test]
fn a_host_that_refuses_the_unused_room_back_is_an_error() {
    unsafe extern "C" fn refuse(_: *mut c_void, _: u32, _: u64) -> i32 {
        abi::STATUS_ERROR
    }
    let mut host = Host {
        ports: vec![Vec::new()],
        last: vec![0],
        reserves: 0,
    };
    let mut writer = writer(&mut host);
    writer.unreserve = refuse;
    let sizes = [8u32];
    let mut out = Outputs::new(&mut writer, &sizes, 16);
    out.push(0, &1u64).unwrap();
    let err = out.flush().unwrap_err();
    assert!(err.contains("15 unused items on port 0"), "{err}");
}
