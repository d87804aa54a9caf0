//! What a kernel asks the host to change for a run whose static data is larger than the RAM
//! cache ([`Kernel::out_of_core`](crate::Kernel::out_of_core)), and its form on the ABI
//! ([`abi::OutOfCoreInfo`]).
//!
//! Out of core each chunk read serves the items queued for that chunk, so a source that
//! keeps more work in flight gets more out of each read. Only the kernel knows which of its
//! settings sets that, what raising it costs in its own memory, and whether the run is long
//! enough for it to pay; only the host knows the budgets, the spill directory and the
//! process's memory. So the kernel asks, and the host decides and raises.

use crate::abi::{self, COUNTER_NAME_LEN};

/// A kernel's ask for a run whose static data is larger than its RAM cache.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OutOfCore {
    /// The kernel has nothing to change out of core.
    Nothing,
    /// It has a setting it could have asked to raise, but raising it would not pay for this
    /// run; the text says why (the host logs it).
    Keep(String),
    /// Raise a pipeline parameter.
    Raise(Raise),
}

/// A pipeline parameter to raise out of core, and what the raise costs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Raise {
    /// The parameter's name in the pipeline's `parameters` (1 to 31 bytes).
    pub parameter: String,
    /// The value to raise it to.
    pub value: u64,
    /// Bytes of host RAM the kernel will declare in `init` with the raised value
    /// ([`KernelSpec::host_memory`](crate::KernelSpec::host_memory)).
    pub host_memory_bytes: u64,
    /// Bytes of disk the spilled queues may take per unit of `value`.
    pub spill_bytes_per_unit: u64,
}

impl Raise {
    /// The ask on the ABI, or why the host would refuse it.
    pub fn to_info(&self) -> Result<abi::OutOfCoreInfo, String> {
        let bytes = self.parameter.as_bytes();
        if bytes.is_empty() || bytes.len() >= COUNTER_NAME_LEN {
            return Err(format!(
                "out-of-core parameter name {:?} must be 1 to {} bytes",
                self.parameter,
                COUNTER_NAME_LEN - 1
            ));
        }
        let mut parameter = [0; COUNTER_NAME_LEN];
        parameter[..bytes.len()].copy_from_slice(bytes);
        Ok(abi::OutOfCoreInfo {
            parameter,
            value: self.value,
            host_memory_bytes: self.host_memory_bytes,
            spill_bytes_per_unit: self.spill_bytes_per_unit,
        })
    }

    /// The ask a kernel wrote, or `None` where its parameter name is empty; an error for a
    /// name that is not UTF-8.
    pub fn from_info(info: &abi::OutOfCoreInfo) -> Result<Option<Raise>, String> {
        let end = info.parameter.iter().position(|&b| b == 0);
        let end = end.unwrap_or(info.parameter.len());
        if end == 0 {
            return Ok(None);
        }
        let parameter = std::str::from_utf8(&info.parameter[..end])
            .map_err(|_| "an out-of-core parameter name that is not UTF-8".to_string())?;
        Ok(Some(Raise {
            parameter: parameter.to_owned(),
            value: info.value,
            host_memory_bytes: info.host_memory_bytes,
            spill_bytes_per_unit: info.spill_bytes_per_unit,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_raise_crosses_the_abi_unchanged_and_a_bad_name_is_refused() {
        let raise = Raise {
            parameter: "max_paths_in_flight".into(),
            value: 1 << 20,
            host_memory_bytes: 12345,
            spill_bytes_per_unit: 4096,
        };
        let info = raise.to_info().unwrap();
        assert_eq!(Raise::from_info(&info), Ok(Some(raise.clone())));
        let zeroed = abi::OutOfCoreInfo {
            parameter: [0; COUNTER_NAME_LEN],
            value: 7,
            host_memory_bytes: 0,
            spill_bytes_per_unit: 0,
        };
        assert_eq!(Raise::from_info(&zeroed), Ok(None));
        for bad in ["", &"x".repeat(COUNTER_NAME_LEN)] {
            let named = Raise {
                parameter: bad.to_owned(),
                ..raise.clone()
            };
            assert!(named.to_info().unwrap_err().contains("1 to 31 bytes"));
        }
        let mut not_utf8 = info;
        not_utf8.parameter[0] = 0xff;
        assert!(Raise::from_info(&not_utf8).is_err());
    }
}
