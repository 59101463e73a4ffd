//! The control lease: at most one holder, a REST client or a websocket connection, which
//! lapses after `server.lease_timeout_s` without a command or a renewal from it.

use super::*;

/// Who holds a lease: a REST client (by its id alone) or one websocket connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Owner {
    Rest,
    Socket(u64),
}

/// The presenter of a command: the lease id it sent, and its websocket connection if any.
#[derive(Debug, Clone, Copy, Default)]
pub struct Presenter<'a> {
    pub lease: Option<&'a str>,
    pub socket: Option<u64>,
}

#[derive(Debug, Clone)]
struct Holder {
    id: String,
    client: String,
    owner: Owner,
    /// The control clock when it was taken, s.
    since_s: f64,
    last_seen: Instant,
    in_flight: usize,
}

impl Holder {
    fn is(&self, p: Presenter<'_>) -> bool {
        match self.owner {
            Owner::Socket(conn) if p.socket == Some(conn) => true,
            _ => p
                .lease
                .is_some_and(|l| constant_time_eq(l.as_bytes(), self.id.as_bytes())),
        }
    }
}

/// What every client may know about the holder.
#[derive(Debug, Clone, PartialEq)]
pub struct HolderInfo {
    pub client: String,
    pub since_s: f64,
    pub owner: Owner,
}

/// A refused take: someone else holds the lease.
#[derive(Debug, Clone)]
pub struct Held(pub HolderInfo);

impl From<Held> for ApiError {
    fn from(Held(h): Held) -> Self {
        ApiError::new(
            ErrorCode::ControlHeld,
            format!(
                "{} holds control (since {:.1} s); take it with force, or wait for it to be released",
                h.client, h.since_s
            ),
        )
    }
}

/// A change of holder, as the line for the events log.
pub type Change = String;

/// The control lease.
#[derive(Debug)]
pub struct Lease {
    holder: Mutex<Option<Holder>>,
    timeout: Duration,
    /// The holder as every client sees it; websockets watch it.
    changes: tokio::sync::watch::Sender<Option<HolderInfo>>,
}

impl Lease {
    pub fn new(timeout_s: f64) -> Self {
        Self {
            holder: Mutex::new(None),
            timeout: softarm_hardware::rig::wait(timeout_s),
            changes: tokio::sync::watch::channel(None).0,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Option<Holder>> {
        self.holder.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// `server.lease_timeout_s`: how long a silent holder keeps the lease, s.
    pub fn timeout_s(&self) -> f64 {
        self.timeout.as_secs_f64()
    }

    pub fn subscribe(&self) -> tokio::sync::watch::Receiver<Option<HolderInfo>> {
        self.changes.subscribe()
    }

    fn publish(&self, holder: Option<&Holder>) {
        let info = holder.map(|h| HolderInfo {
            client: h.client.clone(),
            since_s: h.since_s,
            owner: h.owner,
        });
        self.changes.send_if_modified(|now| {
            let changed = *now != info;
            *now = info;
            changed
        });
    }

    /// Drops a holder that has been silent for longer than the timeout; says who lapsed.
    fn lapse(&self, slot: &mut Option<Holder>, now: Instant) -> Option<Change> {
        let lapsed = slot
            .as_ref()
            .is_some_and(|h| h.in_flight == 0 && now.duration_since(h.last_seen) > self.timeout);
        if lapsed {
            let h = slot.take()?;
            self.publish(None);
            return Some(format!(
                "control: {}'s lease lapsed after {:.0} s without a command",
                h.client,
                self.timeout.as_secs_f64()
            ));
        }
        None
    }

    /// The holder now (after any lapse), and the lapse to log if one happened.
    pub fn holder(&self) -> (Option<HolderInfo>, Option<Change>) {
        let mut slot = self.lock();
        let change = self.lapse(&mut slot, Instant::now());
        (
            slot.as_ref().map(|h| HolderInfo {
                client: h.client.clone(),
                since_s: h.since_s,
                owner: h.owner,
            }),
            change,
        )
    }

    /// Takes the lease for `client`, or renews it for its holder. Another holder refuses,
    /// unless `force`. Answers the lease id and the change to log.
    pub fn take(
        &self,
        client: &str,
        force: bool,
        by: Presenter<'_>,
        owner: Owner,
        now_s: f64,
    ) -> Result<(String, Option<Change>), Held> {
        let mut slot = self.lock();
        let lapsed = self.lapse(&mut slot, Instant::now());
        if let Some(h) = slot.as_mut() {
            if h.is(by) {
                h.last_seen = Instant::now();
                return Ok((h.id.clone(), lapsed));
            }
            if !force {
                return Err(Held(HolderInfo {
                    client: h.client.clone(),
                    since_s: h.since_s,
                    owner: h.owner,
                }));
            }
        }
        let previous = slot.take();
        let id = new_lease_id();
        let holder = Holder {
            id: id.clone(),
            client: client.to_string(),
            owner,
            since_s: now_s,
            last_seen: Instant::now(),
            in_flight: 0,
        };
        self.publish(Some(&holder));
        *slot = Some(holder);
        let message = match previous {
            Some(p) => format!("control: {client} took control from {} (forced)", p.client),
            None => format!("control: {client} took control"),
        };
        Ok((id, Some(lapsed.map_or(message.clone(), |l| format!("{l}; {message}")))))
    }

    /// Renews the lease if `by` holds it, and takes nothing if not (it lapsed, or another took
    /// it); the lapse to log, if one happened first.
    pub fn renew(&self, by: Presenter<'_>) -> Option<Change> {
        let mut slot = self.lock();
        let lapsed = self.lapse(&mut slot, Instant::now());
        if let Some(h) = slot.as_mut().filter(|h| h.is(by)) {
            h.last_seen = Instant::now();
        }
        lapsed
    }

    /// Gives the lease back: only its holder may. Answers the change to log, None when there
    /// was no holder (releasing nothing is not an error).
    pub fn release(&self, by: Presenter<'_>) -> Result<Option<Change>, Held> {
        let mut slot = self.lock();
        let lapsed = self.lapse(&mut slot, Instant::now());
        match slot.as_ref() {
            None => Ok(lapsed),
            Some(h) if h.is(by) => {
                let client = h.client.clone();
                *slot = None;
                self.publish(None);
                Ok(Some(format!("control: {client} released control")))
            }
            Some(h) => Err(Held(HolderInfo {
                client: h.client.clone(),
                since_s: h.since_s,
                owner: h.owner,
            })),
        }
    }

    /// A websocket closed: its lease, if it held one, ends with it.
    pub fn socket_closed(&self, conn: u64) -> Option<Change> {
        let mut slot = self.lock();
        if slot.as_ref().is_some_and(|h| h.owner == Owner::Socket(conn)) {
            let h = slot.take()?;
            self.publish(None);
            return Some(format!("control: {}'s connection closed; control released", h.client));
        }
        None
    }

    /// Lets a command through when nobody holds the lease or its presenter does (renewing it
    /// then); a holder's command counts as in flight until the returned guard drops.
    pub fn admit(&self, by: Presenter<'_>) -> (Result<Option<InFlight<'_>>, Held>, Option<Change>) {
        let mut slot = self.lock();
        let lapsed = self.lapse(&mut slot, Instant::now());
        let result = match slot.as_mut() {
            None => Ok(None),
            Some(h) if h.is(by) => {
                h.last_seen = Instant::now();
                h.in_flight += 1;
                Ok(Some(InFlight {
                    lease: self,
                    id: h.id.clone(),
                }))
            }
            Some(h) => Err(Held(HolderInfo {
                client: h.client.clone(),
                since_s: h.since_s,
                owner: h.owner,
            })),
        };
        (result, lapsed)
    }

    /// A holder's read (a state poll between commands) keeps its lease alive too.
    pub fn touch(&self, by: Presenter<'_>) {
        if by.lease.is_none() && by.socket.is_none() {
            return;
        }
        if let Some(h) = self.lock().as_mut().filter(|h| h.is(by)) {
            h.last_seen = Instant::now();
        }
    }

    /// Lapses a silent holder; the periodic sweep calls this so that every client hears of it.
    pub fn sweep(&self) -> Option<Change> {
        let mut slot = self.lock();
        self.lapse(&mut slot, Instant::now())
    }
}

/// A holder's command in progress: the lease does not lapse under it.
#[derive(Debug)]
pub struct InFlight<'a> {
    lease: &'a Lease,
    id: String,
}

impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        if let Some(h) = self.lease.lock().as_mut().filter(|h| h.id == self.id) {
            h.in_flight = h.in_flight.saturating_sub(1);
            h.last_seen = Instant::now();
        }
    }
}

/// 128 random bits, hex.
fn new_lease_id() -> String {
    use rand::Rng;
    let bytes: [u8; 16] = rand::rng().random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
