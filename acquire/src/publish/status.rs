//! The daemon's publisher of `<prefix>/daemon/status` ([`contract::status`]): the status JSON (the
//! same document `truthcart status --json` returns, see [`contract::control`]) once a second, for
//! monitors that would rather subscribe than poll the control socket.
//!
//! The payload is the JSON's bytes (a `[u8]` slice, at most [`MAX_STATUS_BYTES`]); a
//! document that does not fit is counted and not sent, never cut. The service keeps the
//! latest sample as history, so a subscriber that connects gets it at once.

use contract::schema::{self, IpcService};
use contract::status::{StatusHeader, StatusService, MAX_STATUS_BYTES, STATUS_BUFFER};
use contract::IpcError;
use hal::host_clock::monotonic_ns;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

/// The daemon's publisher of `<prefix>/daemon/status`.
pub struct StatusPublisher {
    publisher: Publisher<IpcService, [u8], StatusHeader>,
    _service: StatusService,
    name: String,
    sequence: u64,
    /// Documents larger than [`MAX_STATUS_BYTES`] (not sent).
    pub oversize: u64,
    /// Samples that could not be loaned or sent.
    pub failures: u64,
}

impl std::fmt::Debug for StatusPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StatusPublisher")
            .field("name", &self.name)
            .field("sequence", &self.sequence)
            .finish_non_exhaustive()
    }
}

impl StatusPublisher {
    /// Creates the service `name` on `node` and its publisher.
    pub fn create(
        node: &Node<IpcService>,
        name: &str,
        max_subscribers: usize,
    ) -> Result<StatusPublisher, IpcError> {
        let service = node
            .service_builder(&schema::service_name(name)?)
            .publish_subscribe::<[u8]>()
            .user_header::<StatusHeader>()
            .max_publishers(1)
            .max_subscribers(max_subscribers)
            .subscriber_max_buffer_size(STATUS_BUFFER)
            .subscriber_max_borrowed_samples(1)
            .history_size(1)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| IpcError::service(name, e))?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(MAX_STATUS_BYTES)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| IpcError::port(name, "publisher", e))?;
        Ok(StatusPublisher {
            publisher,
            _service: service,
            name: name.to_owned(),
            sequence: 0,
            oversize: 0,
            failures: 0,
        })
    }

    /// The service's name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// Samples sent so far.
    pub fn published(&self) -> u64 {
        self.sequence
    }

    /// Publishes one status document; too large a one, or a failed loan or send, is
    /// counted (and logged now and then), never fatal.
    pub fn publish(&mut self, json: &[u8]) {
        if json.len() > MAX_STATUS_BYTES {
            self.oversize += 1;
            if self.oversize.is_power_of_two() {
                log::warn!(
                    "{}: a {}-byte status exceeds {MAX_STATUS_BYTES} bytes: not published \
                     ({} so far)",
                    self.name,
                    json.len(),
                    self.oversize
                );
            }
            return;
        }
        let header = StatusHeader {
            sequence: self.sequence,
            published_host_ns: monotonic_ns(),
        };
        let sent = match self.publisher.loan_slice_uninit(json.len()) {
            Ok(mut sample) => {
                *sample.user_header_mut() = header;
                sample
                    .write_from_slice(json)
                    .send()
                    .map_err(|e| format!("send: {e:?}"))
            }
            Err(e) => Err(format!("loan: {e:?}")),
        };
        match sent {
            Ok(_) => self.sequence += 1,
            Err(e) => {
                self.failures += 1;
                if self.failures.is_power_of_two() {
                    log::warn!("{}: {e} ({} so far)", self.name, self.failures);
                }
            }
        }
    }
}
