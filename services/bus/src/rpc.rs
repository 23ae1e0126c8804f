//! Splice requests over iceoryx2 request-response: the gap detector is the client, the batch
//! node the server, and a request's answer is a stream of [`SplicedChunk`]s.
//!
//! Neither side may lose a chunk: responses do not overflow (`safe_overflow = false`) and the
//! server blocks on a full client for at most the bus's patience (the run's stall timeout).
//! A request from a client the run did not start is dropped unanswered, and an answer from a
//! server the run did not start is refused (services/README.md, "Isolation").

use std::time::Duration;

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::request_response::PortFactory;
use padstream_messages::topics::{Topic, qos};
use padstream_messages::wire::{SpliceRequest, SplicedChunk};

use crate::membership::{self, Membership, Verdict};
use crate::{Bus, BusError, setup, wait_until};

type Factory = PortFactory<ipc::Service, SpliceRequest, (), SplicedChunk, ()>;

/// A request in flight, as the client follows it.
pub type Pending = PendingResponse<ipc::Service, SpliceRequest, (), SplicedChunk, ()>;
/// A request being answered, as the server holds it.
pub type Active = ActiveRequest<ipc::Service, SpliceRequest, (), SplicedChunk, ()>;

/// The gap detector's side.
pub struct SpliceClient {
    service: Factory,
    client: Client<ipc::Service, SpliceRequest, (), SplicedChunk, ()>,
    name: String,
    membership: std::sync::Arc<Membership>,
}

/// The batch node's side.
pub struct SpliceServer {
    service: Factory,
    server: Server<ipc::Service, SpliceRequest, (), SplicedChunk, ()>,
    name: String,
    membership: std::sync::Arc<Membership>,
}

impl Bus {
    fn splice_service(&self) -> Result<(Factory, String), BusError> {
        let name = self.prefix.service(Topic::Splice);
        let service_name = ServiceName::new(&name).map_err(|e| BusError::Name {
            name: name.clone(),
            reason: format!("{e:?}"),
        })?;
        let service = self
            .node
            .service_builder(&service_name)
            .request_response::<SpliceRequest, SplicedChunk>()
            .enable_safe_overflow_for_requests(false)
            .enable_safe_overflow_for_responses(false)
            .enable_fire_and_forget_requests(false)
            .max_active_requests_per_client(qos::MAX_ACTIVE_SPLICE_REQUESTS)
            .max_response_buffer_size(qos::SPLICE_RESPONSE_BUFFER)
            .max_servers(1)
            .max_clients(2)
            .open_or_create()
            .map_err(|e| setup("service", &name)(format!("{e:?}")))?;
        Ok((service, name))
    }

    /// The client of `<prefix>/splice`.
    pub fn splice_client(&self) -> Result<SpliceClient, BusError> {
        let (service, name) = self.splice_service()?;
        let client = service
            .client_builder()
            .create()
            .map_err(|e| setup("client", &name)(format!("{e:?}")))?;
        Ok(SpliceClient {
            service,
            client,
            name,
            membership: self.membership.clone(),
        })
    }

    /// The server of `<prefix>/splice`.
    pub fn splice_server(&self) -> Result<SpliceServer, BusError> {
        let (service, name) = self.splice_service()?;
        let patience = self.patience;
        let server = service
            .server_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                if info.elapsed_time > patience {
                    BackpressureAction::DiscardDataAndFail
                } else {
                    BackpressureAction::Retry
                }
            })
            .create()
            .map_err(|e| setup("server", &name)(format!("{e:?}")))?;
        Ok(SpliceServer {
            service,
            server,
            name,
            membership: self.membership.clone(),
        })
    }
}

impl SpliceClient {
    /// Waits until the run's server exists and connects to it.
    pub fn wait_for_server(&self, timeout: Duration) -> Result<(), BusError> {
        wait_until(
            || self.classify_servers(),
            1,
            timeout,
            &self.name,
            "servers of the run",
        )?;
        self.client
            .update_connections()
            .map_err(|e| BusError::Send {
                service: self.name.clone(),
                reason: format!("{e:?}"),
            })
    }

    /// Sends a request; its answer arrives on the returned handle.
    pub fn send(&self, request: SpliceRequest) -> Result<Pending, BusError> {
        self.client.send_copy(request).map_err(|e| BusError::Send {
            service: self.name.clone(),
            reason: format!("{e:?}"),
        })
    }

    /// Decides on every server now attached; returns how many are the run's.
    fn classify_servers(&self) -> usize {
        self.membership.ours_among(&self.name, "server", |each| {
            self.service.dynamic_config().list_servers(|d| {
                each(d.server_id.value(), d.server_name.to_string(), &d.node_id);
                CallbackProgression::Continue
            })
        })
    }

    /// The next chunk of `pending`, if one is queued; a chunk from a server the run did not
    /// start is refused and counted.
    pub fn receive(&self, pending: &Pending) -> Result<Option<SplicedChunk>, BusError> {
        loop {
            match pending.receive() {
                Ok(Some(r)) => {
                    let server = r.header().server_id().value();
                    if self.membership.known(server).is_none() {
                        self.classify_servers();
                    }
                    if self.membership.known(server) == Some(Verdict::Ours) {
                        return Ok(Some(*r.payload()));
                    }
                    membership::count_rejected();
                }
                Ok(None) => return Ok(None),
                Err(e) => {
                    return Err(BusError::Receive {
                        service: self.name.clone(),
                        reason: format!("{e:?}"),
                    });
                }
            }
        }
    }
}

impl SpliceServer {
    /// Waits until `n` clients of the run exist.
    pub fn wait_for_clients(&self, n: usize, timeout: Duration) -> Result<(), BusError> {
        wait_until(
            || self.classify_clients(),
            n,
            timeout,
            &self.name,
            "clients of the run",
        )?;
        self.connect()
    }

    /// Decides on every client now attached; returns how many are the run's.
    fn classify_clients(&self) -> usize {
        self.membership.ours_among(&self.name, "client", |each| {
            self.service.dynamic_config().list_clients(|d| {
                each(d.client_id.value(), d.client_name.to_string(), &d.node_id);
                CallbackProgression::Continue
            })
        })
    }

    /// Connects to clients that appeared since the last call.
    pub fn connect(&self) -> Result<(), BusError> {
        self.server
            .update_connections()
            .map_err(|e| BusError::Receive {
                service: self.name.clone(),
                reason: format!("{e:?}"),
            })
    }

    /// The next request of one of the run's clients, if one is queued: a foreign client's is
    /// dropped unanswered (it would cost a splice, and block the server on a client that need
    /// not read) and counted.
    pub fn receive(&self) -> Result<Option<Active>, BusError> {
        loop {
            let active = self.server.receive().map_err(|e| BusError::Receive {
                service: self.name.clone(),
                reason: format!("{e:?}"),
            })?;
            let Some(active) = active else {
                return Ok(None);
            };
            let client = active.header().client_id().value();
            if self.membership.known(client).is_none() {
                self.classify_clients();
            }
            if self.membership.known(client) == Some(Verdict::Ours) {
                return Ok(Some(active));
            }
            membership::count_rejected();
        }
    }

    /// Sends one chunk of an answer (blocking on a full client, at most the bus's patience).
    pub fn respond(&self, active: &Active, chunk: SplicedChunk) -> Result<(), BusError> {
        active.send_copy(chunk).map_err(|e| BusError::Send {
            service: self.name.clone(),
            reason: format!("{e:?}"),
        })
    }
}
