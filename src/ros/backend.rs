//! The seam between the bridge and a transport: [`TopicBackend`] is what the bridge's topic
//! tasks need — subscribe with a queue size, and a `next` that tells a message, a lag, an
//! undecodable message and a closed stream apart.
//!
//! Why not roslibrust's `TopicProvider` directly: its `subscribe` has no queue size (the ROS 1
//! implementation fixes it at 10, 50 ms of a 200 Hz IMU), and its `Subscribe::next` folds
//! `Lagged(n)` and a closed channel into one `Error::Unexpected` string, so the lag count
//! would be lost. So there are two implementations:
//! * [`roslibrust::ros1::NodeHandle`], the ROS 1 backend, with its own queue sizes and the
//!   `Lagged(n)` of its `Subscriber::next`;
//! * [`ProviderBackend`], any `TopicProvider` (roslibrust's mock, rosbridge, zenoh …), where
//!   the queue size is the provider's and lag is recovered from the error text when the
//!   provider reports it (`Lagged(n)`), otherwise counted as a transport error.

use std::future::Future;

use roslibrust::{RosMessageType, Subscribe, TopicProvider};

/// What one `next` gave.
#[derive(Debug)]
pub enum Delivery<T> {
    Message(T),
    /// The receive queue overflowed: this many messages were lost before the next one.
    Lagged(u64),
    /// A message arrived but could not be deserialised (wrong type, truncated).
    Undecodable(String),
    /// Another error of the transport; the subscription may recover.
    Transport(String),
    /// The subscription ended (node shut down, channel dropped): subscribe again.
    Closed,
}

/// A transport the bridge can subscribe through. Cloning is cheap (a handle).
pub trait TopicBackend: Clone + Send + Sync + 'static {
    type Subscription<T: RosMessageType>: Send + 'static;

    fn subscribe<T: RosMessageType>(
        &self,
        topic: &str,
        queue_size: usize,
    ) -> impl Future<Output = Result<Self::Subscription<T>, String>> + Send;

    fn next<T: RosMessageType>(
        subscription: &mut Self::Subscription<T>,
    ) -> impl Future<Output = Delivery<T>> + Send;
}

impl TopicBackend for roslibrust::ros1::NodeHandle {
    type Subscription<T: RosMessageType> = roslibrust::ros1::Subscriber<T>;

    async fn subscribe<T: RosMessageType>(
        &self,
        topic: &str,
        queue_size: usize,
    ) -> Result<Self::Subscription<T>, String> {
        roslibrust::ros1::NodeHandle::subscribe::<T>(self, topic, queue_size)
            .await
            .map_err(|e| e.to_string())
    }

    async fn next<T: RosMessageType>(subscription: &mut Self::Subscription<T>) -> Delivery<T> {
        match subscription.next().await {
            Some(Ok(message)) => Delivery::Message(message),
            // roslibrust_ros1 does not export `SubscriberError` (its module is private), so
            // its two variants are told apart by their Debug text: `Lagged(n)` or
            // `DeserializeError("…")`.
            Some(Err(e)) => {
                let debug = format!("{e:?}");
                match lagged_count(&debug).filter(|_| debug.starts_with("Lagged(")) {
                    Some(n) => Delivery::Lagged(n),
                    None => Delivery::Undecodable(e.to_string()),
                }
            }
            None => Delivery::Closed,
        }
    }
}

/// Any roslibrust [`TopicProvider`] as a [`TopicBackend`] (the queue size is the provider's).
#[derive(Clone)]
pub struct ProviderBackend<P>(pub P);

impl<P> TopicBackend for ProviderBackend<P>
where
    P: TopicProvider + Clone + Send + Sync + 'static,
{
    type Subscription<T: RosMessageType> = P::Subscriber<T>;

    async fn subscribe<T: RosMessageType>(
        &self,
        topic: &str,
        _queue_size: usize,
    ) -> Result<Self::Subscription<T>, String> {
        self.0
            .subscribe::<T>(topic.to_string())
            .await
            .map_err(|e| e.to_string())
    }

    async fn next<T: RosMessageType>(subscription: &mut Self::Subscription<T>) -> Delivery<T> {
        match subscription.next().await {
            Ok(message) => Delivery::Message(message),
            Err(roslibrust::Error::SerializationError(e)) => Delivery::Undecodable(e),
            Err(e) => {
                let text = e.to_string();
                match lagged_count(&text) {
                    Some(n) => Delivery::Lagged(n),
                    None => Delivery::Transport(text),
                }
            }
        }
    }
}

/// The `n` of a `Lagged(n)` in an error's text (roslibrust's ROS 1 `Subscribe` impl formats
/// its `SubscriberError` with `{:?}` into `Error::Unexpected`).
fn lagged_count(text: &str) -> Option<u64> {
    let start = text.find("Lagged(")? + "Lagged(".len();
    let end = start + text[start..].find(')')?;
    text[start..end].trim().parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lag_is_recovered_from_provider_errors() {
        assert_eq!(lagged_count("Subscriber got error: Lagged(17)"), Some(17));
        assert_eq!(lagged_count("Channel closed, something was dropped?"), None);
        assert_eq!(lagged_count("Lagged(x)"), None);
    }
}
