//! The iceoryx2 side of the services: opening them with their limits and creating
//! publishers (feature `iceoryx2`).

use core::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::{Builder, PublishSubscribeOpenOrCreateError};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::service_name::ServiceNameError;

use super::*;
use crate::apf_state::ApfState;
use crate::command::ApfCommand;
use crate::config::LiveConfig;
use crate::error::ValidationError;
use crate::frame::{FrameEncoding, FrameHeader};
use crate::geometry::MAX_IMAGE_DIMENSION;
use crate::health::Health;
use crate::joint::JointState;

impl ServiceLimits {
    pub(crate) fn apply<P, H, S>(&self, builder: Builder<P, H, S>) -> Builder<P, H, S>
    where
        P: Debug + IceoryxSend + ?Sized,
        H: Debug + ZeroCopySend,
        S: Service,
    {
        builder
            .max_publishers(self.max_publishers)
            .max_subscribers(self.max_subscribers)
            .max_nodes(self.max_nodes)
            .history_size(self.history_size)
            .subscriber_max_buffer_size(self.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(self.subscriber_max_borrowed_samples)
            .enable_safe_overflow(true)
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for crate::JointState {}
    impl Sealed for crate::ApfCommand {}
    impl Sealed for crate::ApfState {}
    impl Sealed for crate::Health {}
    impl Sealed for crate::LiveConfig {}
    impl Sealed for u16 {}
    impl Sealed for u8 {}
}

/// A fixed-size message type and the limits of the services that carry it.
pub trait Message: sealed::Sealed + Copy + Debug + ZeroCopySend + 'static {
    /// The limits of every service of this type.
    const LIMITS: ServiceLimits;

    /// The type's `validate()`, for code generic over messages.
    fn validate(&self) -> Result<(), ValidationError>;
}

impl Message for JointState {
    const LIMITS: ServiceLimits = JOINT_STATE_LIMITS;

    fn validate(&self) -> Result<(), ValidationError> {
        JointState::validate(self)
    }
}

impl Message for ApfCommand {
    const LIMITS: ServiceLimits = APF_COMMAND_LIMITS;

    fn validate(&self) -> Result<(), ValidationError> {
        ApfCommand::validate(self)
    }
}

impl Message for ApfState {
    const LIMITS: ServiceLimits = APF_STATE_LIMITS;

    fn validate(&self) -> Result<(), ValidationError> {
        ApfState::validate(self)
    }
}

impl Message for Health {
    const LIMITS: ServiceLimits = HEALTH_LIMITS;

    fn validate(&self) -> Result<(), ValidationError> {
        Health::validate(self)
    }
}

impl Message for LiveConfig {
    const LIMITS: ServiceLimits = LIVE_CONFIG_LIMITS;

    fn validate(&self) -> Result<(), ValidationError> {
        LiveConfig::validate(self)
    }
}

/// The element type of a frame payload: `u16` for depth, `u8` for colour.
pub trait FramePixel: sealed::Sealed + Copy + Debug + ZeroCopySend + 'static {
    /// The encoding of frames with this element type.
    const ENCODING: FrameEncoding;
}

impl FramePixel for u16 {
    const ENCODING: FrameEncoding = FrameEncoding::Depth16;
}

impl FramePixel for u8 {
    const ENCODING: FrameEncoding = FrameEncoding::Bgr8;
}

/// A message service: payload `T`, no user header.
pub type MessageService<S, T> = PortFactory<S, T, ()>;

/// A frame service: payload `[P]`, user header [`FrameHeader`].
pub type FrameService<S, P> = PortFactory<S, [P], FrameHeader>;

/// Failure to open or create a service.
#[non_exhaustive]
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ServiceOpenError {
    /// The name is not a valid iceoryx2 service name (empty, too long, reserved prefix).
    #[error("\"{name}\" is not a valid service name: {source}")]
    InvalidName {
        /// The name given.
        name: String,
        /// iceoryx2's reason.
        source: ServiceNameError,
    },
    /// iceoryx2 could neither open nor create the service, e.g. because it exists with
    /// another type (or schema version) or smaller limits.
    #[error("service \"{name}\" could not be opened or created: {source}")]
    OpenOrCreate {
        /// The service name.
        name: String,
        /// iceoryx2's reason.
        source: PublishSubscribeOpenOrCreateError,
    },
    /// iceoryx2 could neither open nor create the event service beside a frame service,
    /// e.g. because it exists with smaller limits.
    #[error("event service \"{name}\" could not be opened or created: {source}")]
    OpenOrCreateEvent {
        /// The service name.
        name: String,
        /// iceoryx2's reason.
        source: EventOpenOrCreateError,
    },
}

/// Failure to create a port (publisher).
#[non_exhaustive]
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PortCreateError {
    /// A frame publisher was asked for an image size outside `[1, max]` in either
    /// dimension.
    #[error("frame size {width} × {height} is outside [1, {max}] × [1, {max}]")]
    InvalidFrameSize {
        /// Width asked for, pixels.
        width: u32,
        /// Height asked for, pixels.
        height: u32,
        /// Largest dimension allowed, [`MAX_IMAGE_DIMENSION`].
        max: u32,
    },
    /// iceoryx2 could not create the publisher, e.g. because the service already has
    /// `max_publishers`.
    #[error("publisher could not be created: {source}")]
    Publisher {
        /// iceoryx2's reason.
        #[from]
        source: PublisherCreateError,
    },
}

fn service_name(name: &str) -> Result<ServiceName, ServiceOpenError> {
    ServiceName::new(name).map_err(|source| ServiceOpenError::InvalidName {
        name: name.to_owned(),
        source,
    })
}

/// Opens the message service `name` of type `T`, creating it when it does not exist, with
/// `T::LIMITS`.
pub fn open_service<S: Service, T: Message>(
    node: &Node<S>,
    name: &str,
) -> Result<MessageService<S, T>, ServiceOpenError> {
    let builder = node
        .service_builder(&service_name(name)?)
        .publish_subscribe::<T>();
    T::LIMITS
        .apply(builder)
        .open_or_create()
        .map_err(|source| ServiceOpenError::OpenOrCreate {
            name: name.to_owned(),
            source,
        })
}

/// Opens the frame service `name` of element type `P`, creating it when it does not
/// exist, with [`FRAME_LIMITS`].
pub fn open_frame_service<S: Service, P: FramePixel>(
    node: &Node<S>,
    name: &str,
) -> Result<FrameService<S, P>, ServiceOpenError> {
    let builder = node
        .service_builder(&service_name(name)?)
        .publish_subscribe::<[P]>()
        .user_header::<FrameHeader>();
    FRAME_LIMITS
        .apply(builder)
        .open_or_create()
        .map_err(|source| ServiceOpenError::OpenOrCreate {
            name: name.to_owned(),
            source,
        })
}

/// Opens the event service beside the frame service `name` (an event service of the same
/// name), creating it when it does not exist: the frame's publisher notifies it once a
/// frame (with its companions, such as the colour frame of a depth frame) is sent, so a
/// reader can wait for it instead of polling. As many notifiers and listeners as
/// [`FRAME_LIMITS`] has publishers and subscribers.
pub fn open_frame_event<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, ServiceOpenError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(FRAME_LIMITS.max_publishers)
        .max_listeners(FRAME_LIMITS.max_subscribers)
        .max_nodes(FRAME_LIMITS.max_nodes)
        .open_or_create()
        .map_err(|source| ServiceOpenError::OpenOrCreateEvent {
            name: name.to_owned(),
            source,
        })
}

/// Opens a depth frame service ([`CAMERA_DEPTH`], [`SCENE_OBSTACLES`],
/// [`SCENE_WORKPIECES`]).
pub fn open_depth_service<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<FrameService<S, u16>, ServiceOpenError> {
    open_frame_service(node, name)
}

/// Opens a colour frame service ([`CAMERA_COLOR`]).
pub fn open_color_service<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<FrameService<S, u8>, ServiceOpenError> {
    open_frame_service(node, name)
}

/// Opens a [`JointState`] service ([`ROBOT_JOINT_STATE`]).
pub fn open_joint_state_service<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<MessageService<S, JointState>, ServiceOpenError> {
    open_service(node, name)
}

/// Opens an [`ApfCommand`] service ([`APF_COMMAND`]).
pub fn open_apf_command_service<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<MessageService<S, ApfCommand>, ServiceOpenError> {
    open_service(node, name)
}

/// Opens a [`Health`] service (`&health_service("apf")`).
pub fn open_health_service<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<MessageService<S, Health>, ServiceOpenError> {
    open_service(node, name)
}

/// Opens a [`LiveConfig`] service ([`CONFIG_LIVE`]).
pub fn open_live_config_service<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<MessageService<S, LiveConfig>, ServiceOpenError> {
    open_service(node, name)
}

/// Creates a publisher on a message service with `T::LIMITS`' loan limit.
pub fn create_publisher<S: Service, T: Message>(
    service: &MessageService<S, T>,
) -> Result<Publisher<S, T, ()>, PortCreateError> {
    Ok(service
        .publisher_builder()
        .max_loaned_samples(T::LIMITS.publisher_max_loaned_samples)
        .create()?)
}

/// Creates a publisher of `width × height` frames on a frame service: it preallocates
/// [`FRAME_LIMITS`]' samples of exactly `width × height × channels` elements and cannot
/// loan larger ones (static allocation).
///
/// ```
/// use dapf_ipc_types::services::{self, create_frame_publisher, open_depth_service};
/// use dapf_ipc_types::{
///     validate_depth_frame, CameraIntrinsics, FrameEncoding, FrameHeader, Pose, SampleHeader,
/// };
/// use iceoryx2::prelude::*;
///
/// # fn main() -> Result<(), Box<dyn core::error::Error>> {
/// let node = NodeBuilder::new().create::<ipc::Service>()?;
/// # let name = format!("dapf-doc-{}/{}", std::process::id(), services::CAMERA_DEPTH);
/// # let name = name.as_str();
/// // A process uses `let name = services::CAMERA_DEPTH;`
/// let depth = open_depth_service(&node, name)?;
/// let publisher = create_frame_publisher(&depth, 640, 480)?;
/// let subscriber = depth.subscriber_builder().create()?;
///
/// let mut frame = publisher.loan_slice_uninit(640 * 480)?;
/// *frame.user_header_mut() = FrameHeader {
///     header: SampleHeader::origin(1, 1_000_000),
///     intrinsics: CameraIntrinsics {
///         fx: 615.0,
///         fy: 615.0,
///         cx: 320.0,
///         cy: 240.0,
///         width: 640,
///         height: 480,
///     },
///     camera_pose: Pose::IDENTITY,
///     depth_scale_m: 0.001,
///     encoding: FrameEncoding::Depth16.into(),
///     reserved: 0,
/// };
/// frame.write_from_fn(|pixel| (pixel % 4000) as u16).send()?;
///
/// let received = subscriber.receive()?.ok_or("no frame")?;
/// validate_depth_frame(received.user_header(), received.payload().len())?;
/// assert_eq!(received.payload()[4001], 1);
/// # Ok(())
/// # }
/// ```
pub fn create_frame_publisher<S: Service, P: FramePixel>(
    service: &FrameService<S, P>,
    width: u32,
    height: u32,
) -> Result<Publisher<S, [P], FrameHeader>, PortCreateError> {
    let dimensions = 1..=MAX_IMAGE_DIMENSION;
    if !dimensions.contains(&width) || !dimensions.contains(&height) {
        return Err(PortCreateError::InvalidFrameSize {
            width,
            height,
            max: MAX_IMAGE_DIMENSION,
        });
    }
    let len = width as usize * height as usize * P::ENCODING.channels();
    Ok(service
        .publisher_builder()
        .initial_max_slice_len(len)
        .allocation_strategy(AllocationStrategy::Static)
        .max_loaned_samples(FRAME_LIMITS.publisher_max_loaned_samples)
        .create()?)
}
