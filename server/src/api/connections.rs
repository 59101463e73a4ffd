//! The console's open TCP connections: each is told apart (the rate limits are kept per token
//! and per connection, [`super::access::rate`]), and there are at most `server.max_connections`
//! of them that have not yet presented a valid token.
//!
//! A plain cap would shut out the e-stop itself: a client that opens connections and sends
//! nothing (or a body it never finishes) would fill it. So when a connection opens past the cap,
//! the oldest one that has never presented a valid token is shed; an authenticated connection
//! (a page's websocket, a script's keep-alive) never is, and neither is the one just opened.
//! With the cap under the process's descriptor limit, a new connection always finds a
//! descriptor, and the e-stop it carries is answered.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// One open connection, in the extensions of each of its requests.
#[derive(Debug)]
pub struct Connection {
    /// Unique for the process's life, in the order they opened.
    pub id: u64,
    authenticated: AtomicBool,
    shed: tokio::sync::Notify,
}

impl Connection {
    /// A valid token came on this connection: it is never shed.
    pub fn authenticated(&self) {
        self.authenticated.store(true, Ordering::Relaxed);
    }

    /// Resolves when the connection is shed to make room.
    pub async fn shed(&self) {
        self.shed.notified().await;
    }
}

/// The open connections, and the cap on those that have not authenticated.
#[derive(Debug)]
pub struct Connections {
    max: usize,
    next: AtomicU64,
    open: Mutex<BTreeMap<u64, Arc<Connection>>>,
}

impl Connections {
    pub fn new(max_connections: usize) -> Self {
        Self {
            max: max_connections,
            next: AtomicU64::new(1),
            open: Mutex::new(BTreeMap::new()),
        }
    }

    /// Registers a new connection; past the cap, sheds the oldest one that never authenticated.
    pub fn open(&self) -> Arc<Connection> {
        let connection = Arc::new(Connection {
            id: self.next.fetch_add(1, Ordering::Relaxed),
            authenticated: AtomicBool::new(false),
            shed: tokio::sync::Notify::new(),
        });
        let mut open = self.open.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        open.insert(connection.id, connection.clone());
        if open.len() > self.max {
            // The map is in the order they opened; the new one is last and is never the one.
            let oldest = open
                .values()
                .take(open.len() - 1)
                .find(|c| !c.authenticated.load(Ordering::Relaxed))
                .map(|c| c.id);
            if let Some(id) = oldest.and_then(|id| open.remove(&id)) {
                // A permit is stored if its task is not waiting yet.
                id.shed.notify_one();
            }
        }
        connection
    }

    /// Forgets a connection that has closed (or was shed).
    pub fn close(&self, id: u64) {
        self.open
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .remove(&id);
    }

    /// How many are open now.
    #[cfg(test)]
    fn len(&self) -> usize {
        self.open
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn past_the_cap_the_oldest_unauthenticated_is_shed_never_an_authenticated_one() {
        let connections = Connections::new(3);
        let page = connections.open();
        page.authenticated();
        let idle = connections.open();
        let script = connections.open();
        assert_eq!(connections.len(), 3);
        // A fourth: the oldest that never authenticated goes, not the page before it.
        let fourth = connections.open();
        tokio::time::timeout(std::time::Duration::from_secs(1), idle.shed())
            .await
            .expect("the idle connection is told to close");
        assert_eq!(connections.len(), 3);
        // All authenticated but the newest: nothing is shed, the newest stays.
        script.authenticated();
        fourth.authenticated();
        let fifth = connections.open();
        assert_eq!(connections.len(), 4);
        let shed = tokio::time::timeout(std::time::Duration::from_millis(50), fifth.shed()).await;
        assert!(shed.is_err(), "the newest connection was shed");
        connections.close(fifth.id);
        connections.close(page.id);
        assert_eq!(connections.len(), 2);
    }
}
