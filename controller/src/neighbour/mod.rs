//! The neighbour exchange of one distributed agent (`docs/distributed.md`): the message
//! ([`StateMsg`]), the lock-free hand-off to the middleware thread ([`exchange`]).

mod exchange;
mod msg;

pub use exchange::{exchange, Closed, Exchange, InboxTx, Outbox, OutboxRx, EXCHANGE_CAPACITY};
pub use msg::{MsgError, StateMsg, MSG_LEN};
