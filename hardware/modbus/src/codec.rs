//! Values to and from 16-bit registers, and the plan of transactions: adjacent channels of one
//! table are read, or written, in one request.

use crate::map::{Channel, RegisterType, Table, WordOrder};

/// The engineering value of a channel's raw registers (`raw * scale + offset`).
pub fn decode(channel: &Channel, words: &[u16], order: WordOrder) -> f64 {
    let raw = match channel.register_type() {
        None => f64::from(u8::from(words.first().is_some_and(|w| *w != 0))),
        Some(RegisterType::U16) => f64::from(words[0]),
        Some(RegisterType::I16) => f64::from(words[0] as i16),
        Some(RegisterType::U32) => f64::from(join(words, order)),
        Some(RegisterType::F32) => f64::from(f32::from_bits(join(words, order))),
    };
    raw * channel.scale + channel.offset
}

/// The raw registers for an engineering value (`(value - offset) / scale`), rounded and
/// clamped to the type's range. A bit is on for any value >= 0.5.
pub fn encode(channel: &Channel, value: f64, order: WordOrder) -> Vec<u16> {
    let raw = (value - channel.offset) / channel.scale;
    let raw = if raw.is_finite() { raw } else { 0.0 };
    match channel.register_type() {
        None => vec![u16::from(raw >= 0.5)],
        Some(RegisterType::U16) => vec![raw.round().clamp(0.0, 65535.0) as u16],
        Some(RegisterType::I16) => vec![raw.round().clamp(-32768.0, 32767.0) as i16 as u16],
        Some(RegisterType::U32) => split(raw.round().clamp(0.0, f64::from(u32::MAX)) as u32, order).to_vec(),
        Some(RegisterType::F32) => split((raw as f32).to_bits(), order).to_vec(),
    }
}

fn join(words: &[u16], order: WordOrder) -> u32 {
    let (hi, lo) = match order {
        WordOrder::Big => (words[0], words[1]),
        WordOrder::Little => (words[1], words[0]),
    };
    (u32::from(hi) << 16) | u32::from(lo)
}

fn split(v: u32, order: WordOrder) -> [u16; 2] {
    let (hi, lo) = ((v >> 16) as u16, v as u16);
    match order {
        WordOrder::Big => [hi, lo],
        WordOrder::Little => [lo, hi],
    }
}

/// One request: `count` addresses of `table` from `start`, covering some channels.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Block {
    pub table: Table,
    pub start: u16,
    pub count: u16,
    /// Indices into the channel list the plan was made from.
    pub members: Vec<usize>,
}

/// Modbus caps one request at 125 registers or 1968 bits; stay well inside.
const MAX_BLOCK: u32 = 120;

/// Groups channels into blocks of adjacent addresses per table (gaps are never read: a device
/// may refuse an address it does not map).
pub fn plan(channels: &[Channel]) -> Vec<Block> {
    let mut order: Vec<usize> = (0..channels.len()).collect();
    order.sort_by_key(|&i| (channels[i].table, channels[i].address));
    let mut blocks: Vec<Block> = Vec::new();
    for i in order {
        let c = &channels[i];
        match blocks.last_mut() {
            Some(b)
                if b.table == c.table
                    && u32::from(b.start) + u32::from(b.count) == u32::from(c.address)
                    && u32::from(b.count + c.width()) <= MAX_BLOCK =>
            {
                b.count += c.width();
                b.members.push(i);
            }
            _ => blocks.push(Block {
                table: c.table,
                start: c.address,
                count: c.width(),
                members: vec![i],
            }),
        }
    }
    blocks
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ch(table: Table, address: u16, kind: Option<RegisterType>) -> Channel {
        Channel {
            table,
            address,
            kind,
            scale: 1.0,
            offset: 0.0,
        }
    }

    #[test]
    fn values_round_trip_through_every_type_and_word_order() {
        for order in [WordOrder::Big, WordOrder::Little] {
            let f = ch(Table::Holding, 0, Some(RegisterType::F32));
            assert_eq!(decode(&f, &encode(&f, 3.25, order), order), 3.25);
            let u = ch(Table::Holding, 0, Some(RegisterType::U32));
            assert_eq!(decode(&u, &encode(&u, 70000.0, order), order), 70000.0);
        }
        // Big-endian f32 1.0 is 0x3F80 0x0000.
        let f = ch(Table::Input, 0, Some(RegisterType::F32));
        assert_eq!(encode(&f, 1.0, WordOrder::Big), vec![0x3F80, 0]);
        assert_eq!(encode(&f, 1.0, WordOrder::Little), vec![0, 0x3F80]);
        let i = ch(Table::Input, 0, Some(RegisterType::I16));
        assert_eq!(decode(&i, &[0xFFFF], WordOrder::Big), -1.0);
        // A 16-bit DAC at 10 V full scale: 1 count = 10/65535 V.
        let dac = Channel {
            scale: 10.0 / 65535.0,
            ..ch(Table::Holding, 0, Some(RegisterType::U16))
        };
        assert_eq!(encode(&dac, 5.0, WordOrder::Big), vec![32768]);
        assert_eq!(encode(&dac, 20.0, WordOrder::Big), vec![65535]);
        let coil = ch(Table::Coil, 3, None);
        assert_eq!(encode(&coil, 1.0, WordOrder::Big), vec![1]);
        assert_eq!(decode(&coil, &[0], WordOrder::Big), 0.0);
    }

    #[test]
    fn adjacent_channels_share_a_request_and_gaps_split_it() {
        let f = Some(RegisterType::F32);
        let channels = [
            ch(Table::Input, 4, f),
            ch(Table::Input, 0, f),
            ch(Table::Input, 2, f),
            ch(Table::Input, 10, f),
            ch(Table::Coil, 0, None),
            ch(Table::Coil, 1, None),
        ];
        let blocks = plan(&channels);
        assert_eq!(blocks.len(), 3, "{blocks:?}");
        assert_eq!(
            (blocks[0].start, blocks[0].count, blocks[0].members.clone()),
            (0, 6, vec![1, 2, 0])
        );
        assert_eq!((blocks[1].start, blocks[1].count), (10, 2));
        assert_eq!((blocks[2].table, blocks[2].count), (Table::Coil, 2));
    }
}
