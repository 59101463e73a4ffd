//! One Modbus transaction: connecting to the device, reading a block and writing one, each
//! with its timeout and its round-trip time counted.

use super::*;

/// A failed transaction.
#[derive(Debug)]
pub(super) enum TxError {
    /// No answer in time, or the connection failed: reconnect.
    Link(String),
    /// The device answered with a Modbus exception: the connection is fine.
    Exception(String),
}

/// Why the device could not be reached.
#[derive(Debug, thiserror::Error)]
pub(super) enum ConnectError {
    #[error("cannot resolve {address}: {source}")]
    Resolve { address: String, source: std::io::Error },
    #[error("{address} resolves to no address")]
    NoAddress { address: String },
    #[error("cannot connect to {address}: {source}")]
    Connect { address: String, source: std::io::Error },
    #[error("cannot connect to {address}: no answer in {ms} ms")]
    Timeout { address: String, ms: u128 },
    #[error("cannot open {device}: {source}")]
    Open {
        device: String,
        source: tokio_serial::Error,
    },
}

pub(super) async fn connect(map: &RigMap) -> Result<Context, ConnectError> {
    let l = &map.link;
    let slave = Slave(l.unit_id);
    match l.transport {
        Transport::Tcp => {
            let address = l.address.clone().unwrap_or_default();
            let addrs: Vec<std::net::SocketAddr> = tokio::net::lookup_host(address.as_str())
                .await
                .map_err(|source| ConnectError::Resolve {
                    address: address.clone(),
                    source,
                })?
                .collect();
            let addr = *addrs.first().ok_or_else(|| ConnectError::NoAddress {
                address: address.clone(),
            })?;
            let connect_timeout = Duration::from_millis((l.timeout_ms * 10).clamp(200, 2000));
            match tokio::time::timeout(connect_timeout, tokio_modbus::client::tcp::connect_slave(addr, slave)).await {
                Ok(Ok(ctx)) => Ok(ctx),
                Ok(Err(source)) => Err(ConnectError::Connect { address, source }),
                Err(_) => Err(ConnectError::Timeout {
                    address,
                    ms: connect_timeout.as_millis(),
                }),
            }
        }
        Transport::Rtu => {
            let device = l.device.clone().unwrap_or_default();
            let parity = match l.parity {
                Parity::None => tokio_serial::Parity::None,
                Parity::Even => tokio_serial::Parity::Even,
                Parity::Odd => tokio_serial::Parity::Odd,
            };
            let stop_bits = if l.stop_bits == 2 {
                tokio_serial::StopBits::Two
            } else {
                tokio_serial::StopBits::One
            };
            let builder = tokio_serial::new(device.to_string_lossy(), l.baud)
                .parity(parity)
                .stop_bits(stop_bits)
                .timeout(Duration::from_millis(l.timeout_ms));
            let port = tokio_serial::SerialStream::open(&builder).map_err(|source| ConnectError::Open {
                device: device.display().to_string(),
                source,
            })?;
            Ok(tokio_modbus::client::rtu::attach_slave(port, slave))
        }
    }
}

/// One transaction with its timeout and round-trip time.
pub(super) async fn read(
    ctx: &mut Context,
    block: &Block,
    plan: &Plan,
    shared: &LinkShared,
) -> Result<Vec<u16>, TxError> {
    let started = Instant::now();
    let answer = tokio::time::timeout(plan.timeout, async {
        match block.table {
            Table::Input => ctx.read_input_registers(block.start, block.count).await,
            Table::Holding => ctx.read_holding_registers(block.start, block.count).await,
            Table::Coil => ctx
                .read_coils(block.start, block.count)
                .await
                .map(|r| r.map(|bits| bits.iter().map(|b| u16::from(*b)).collect())),
            Table::Discrete => ctx
                .read_discrete_inputs(block.start, block.count)
                .await
                .map(|r| r.map(|bits| bits.iter().map(|b| u16::from(*b)).collect())),
        }
    })
    .await;
    let what = || {
        format!(
            "read of {} {}..{}",
            block.table.name(),
            block.start,
            u32::from(block.start) + u32::from(block.count) - 1
        )
    };
    let words = settle(answer, what, plan, started, shared)?;
    if words.len() < usize::from(block.count) {
        return Err(TxError::Exception(format!(
            "{}: the device answered {} values for {}",
            what(),
            words.len(),
            block.count
        )));
    }
    Ok(words)
}

pub(super) async fn write(
    ctx: &mut Context,
    table: Table,
    start: u16,
    words: &[u16],
    plan: &Plan,
    shared: &LinkShared,
) -> Result<(), TxError> {
    let started = Instant::now();
    let answer = tokio::time::timeout(plan.timeout, async {
        match (table, words.len()) {
            (Table::Coil, 1) => ctx.write_single_coil(start, words[0] != 0).await,
            (Table::Coil, _) => {
                let bits: Vec<bool> = words.iter().map(|w| *w != 0).collect();
                ctx.write_multiple_coils(start, &bits).await
            }
            _ => ctx.write_multiple_registers(start, words).await,
        }
    })
    .await;
    let what = || {
        format!(
            "write of {} {}..{}",
            table.name(),
            start,
            usize::from(start) + words.len().max(1) - 1
        )
    };
    settle(answer, what, plan, started, shared)
}

pub(super) type Answer<T> = Result<Result<Result<T, ExceptionCode>, tokio_modbus::Error>, tokio::time::error::Elapsed>;

pub(super) fn settle<T>(
    answer: Answer<T>,
    what: impl Fn() -> String,
    plan: &Plan,
    started: Instant,
    shared: &LinkShared,
) -> Result<T, TxError> {
    match answer {
        Err(_) => Err(TxError::Link(format!(
            "{}: no answer within {} ms",
            what(),
            plan.timeout.as_millis()
        ))),
        Ok(Err(e)) => Err(TxError::Link(format!("{}: {e}", what()))),
        Ok(Ok(Err(code))) => {
            shared.round_trip(started.elapsed().as_secs_f64() * 1e3);
            Err(TxError::Exception(format!(
                "{}: the device answered exception {code:?}",
                what()
            )))
        }
        Ok(Ok(Ok(v))) => {
            shared.round_trip(started.elapsed().as_secs_f64() * 1e3);
            Ok(v)
        }
    }
}
