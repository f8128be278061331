//! A blocking RTDE client: connect, negotiate protocol version 2, read the controller
//! version, set up an output recipe, start, and read its data packages. Used by the `ur`
//! backend's RTDE thread and by `dapf ur check`. Text messages (`M`) that arrive between
//! replies are skipped.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::Duration;

use crate::rtde::{
    self, decode_server, encode_client, frame, offsets, split_names, ClientPackage, DataType,
    DecodeError, RecipeError, ServerPackage,
};

/// Why the client failed; names the address.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClientError {
    /// The address does not resolve.
    #[error("{addr}: cannot resolve: {source}")]
    Resolve {
        /// `host:port`.
        addr: String,
        /// What failed.
        source: io::Error,
    },
    /// Connecting, reading or writing failed (refused, timed out, closed).
    #[error("{addr}: {what}: {source}")]
    Io {
        /// `host:port`.
        addr: String,
        /// What the client was doing.
        what: &'static str,
        /// What failed.
        source: io::Error,
    },
    /// The controller closed the connection.
    #[error("{addr}: the controller closed the connection")]
    Closed {
        /// `host:port`.
        addr: String,
    },
    /// The controller sent bytes that are not a package.
    #[error("{addr}: {source}")]
    Decode {
        /// `host:port`.
        addr: String,
        /// What is wrong.
        source: DecodeError,
    },
    /// The controller refused a request.
    #[error("{addr}: the controller refused {what}")]
    Refused {
        /// `host:port`.
        addr: String,
        /// The request.
        what: &'static str,
    },
    /// The output recipe cannot be used.
    #[error("{addr}: {source}")]
    Recipe {
        /// `host:port`.
        addr: String,
        /// Why.
        source: RecipeError,
    },
    /// A data package does not match the recipe.
    #[error("{addr}: data package of recipe {recipe_id} with {got} bytes of fields, the recipe needs {expected}")]
    Fields {
        /// `host:port`.
        addr: String,
        /// The recipe id received.
        recipe_id: u8,
        /// Bytes received.
        got: usize,
        /// Bytes the recipe needs.
        expected: usize,
    },
}

/// The controller's software version (`v`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControllerVersion {
    /// Major: 5 on e-Series, 3 on CB3.
    pub major: u32,
    /// Minor.
    pub minor: u32,
    /// Bugfix.
    pub bugfix: u32,
    /// Build.
    pub build: u32,
}

impl std::fmt::Display for ControllerVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}.{}.{}.{}",
            self.major, self.minor, self.bugfix, self.build
        )
    }
}

/// A connection to a controller's RTDE server.
pub struct RtdeClient {
    addr: String,
    stream: TcpStream,
    rx: Vec<u8>,
    /// Valid bytes in `rx`.
    len: usize,
    /// Bytes at the front of `rx` that belong to the package last returned.
    used: usize,
    tx: Vec<u8>,
    recipe_id: u8,
    types: Vec<DataType>,
    offsets: Vec<usize>,
    fields_len: usize,
}

/// A data package of the output recipe: its fields and where each starts.
pub struct Data<'a> {
    /// The fields, in recipe order (length checked against the recipe).
    pub fields: &'a [u8],
    /// Byte offset of each field in `fields`.
    pub offsets: &'a [usize],
}

impl RtdeClient {
    /// Connects to `host:port` within `timeout`; reads then time out after `timeout` too.
    ///
    /// # Errors
    /// [`ClientError::Resolve`] or [`ClientError::Io`].
    pub fn connect(host: &str, port: u16, timeout: Duration) -> Result<RtdeClient, ClientError> {
        let addr = format!("{host}:{port}");
        let target: SocketAddr = (host, port)
            .to_socket_addrs()
            .map_err(|source| ClientError::Resolve {
                addr: addr.clone(),
                source,
            })?
            .next()
            .ok_or_else(|| ClientError::Resolve {
                addr: addr.clone(),
                source: io::Error::new(io::ErrorKind::NotFound, "no address"),
            })?;
        let io_err = |what| {
            let addr = addr.clone();
            move |source| ClientError::Io { addr, what, source }
        };
        let stream = TcpStream::connect_timeout(&target, timeout).map_err(io_err("connect"))?;
        stream
            .set_nodelay(true)
            .map_err(io_err("set TCP_NODELAY"))?;
        stream
            .set_read_timeout(Some(timeout))
            .map_err(io_err("set the read timeout"))?;
        stream
            .set_write_timeout(Some(timeout))
            .map_err(io_err("set the write timeout"))?;
        Ok(RtdeClient {
            addr,
            stream,
            rx: vec![0; rtde::MAX_PACKAGE_LEN * 2],
            len: 0,
            used: 0,
            tx: Vec::with_capacity(1024),
            recipe_id: 0,
            types: Vec::new(),
            offsets: Vec::new(),
            fields_len: 0,
        })
    }

    /// `host:port`.
    #[must_use]
    pub fn addr(&self) -> &str {
        &self.addr
    }

    /// The local address of the connection (the interface that reaches the controller).
    ///
    /// # Errors
    /// The socket's error.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.stream.local_addr()
    }

    /// Sets the read timeout (the stream's, after setup).
    ///
    /// # Errors
    /// The socket's error.
    pub fn set_read_timeout(&self, timeout: Duration) -> io::Result<()> {
        self.stream.set_read_timeout(Some(timeout))
    }

    fn send(&mut self, pkg: &ClientPackage<'_>) -> Result<(), ClientError> {
        self.tx.clear();
        // Every request this client sends is far below the package limit.
        encode_client(pkg, &mut self.tx).map_err(|_| ClientError::Refused {
            addr: self.addr.clone(),
            what: "a request longer than an RTDE package",
        })?;
        self.stream
            .write_all(&self.tx)
            .map_err(|source| ClientError::Io {
                addr: self.addr.clone(),
                what: "send",
                source,
            })
    }

    /// The next package from the controller (blocking up to the read timeout).
    ///
    /// # Errors
    /// [`ClientError`]: I/O, closed, or not a package.
    pub fn next_package(&mut self) -> Result<ServerPackage<'_>, ClientError> {
        if self.used > 0 {
            self.rx.copy_within(self.used..self.len, 0);
            self.len -= self.used;
            self.used = 0;
        }
        loop {
            let framed = frame(&self.rx[..self.len]).map_err(|source| ClientError::Decode {
                addr: self.addr.clone(),
                source,
            })?;
            if let Some((_, _, n)) = framed {
                self.used = n;
                return decode_server(&self.rx[..n]).map_err(|source| ClientError::Decode {
                    addr: self.addr.clone(),
                    source,
                });
            }
            let got = match self.stream.read(&mut self.rx[self.len..]) {
                Ok(0) => {
                    return Err(ClientError::Closed {
                        addr: self.addr.clone(),
                    })
                }
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(source) => {
                    return Err(ClientError::Io {
                        addr: self.addr.clone(),
                        what: "receive",
                        source,
                    })
                }
            };
            self.len += got;
        }
    }

    /// Sends `pkg` and returns the first reply that `take` accepts (other packages —
    /// text messages, data — are skipped).
    fn request<T>(
        &mut self,
        pkg: &ClientPackage<'_>,
        mut take: impl FnMut(&ServerPackage<'_>) -> Option<T>,
    ) -> Result<T, ClientError> {
        self.send(pkg)?;
        loop {
            if let Some(v) = take(&self.next_package()?) {
                return Ok(v);
            }
        }
    }

    /// Asks for protocol version 2.
    ///
    /// # Errors
    /// [`ClientError::Refused`] when the controller does not speak it (a CB3 before 3.4).
    pub fn negotiate(&mut self) -> Result<(), ClientError> {
        let accepted = self.request(
            &ClientPackage::RequestProtocolVersion {
                version: rtde::PROTOCOL_VERSION,
            },
            |p| match p {
                ServerPackage::ProtocolVersion { accepted } => Some(*accepted),
                _ => None,
            },
        )?;
        if accepted {
            Ok(())
        } else {
            Err(ClientError::Refused {
                addr: self.addr.clone(),
                what: "RTDE protocol version 2",
            })
        }
    }

    /// The controller's software version.
    ///
    /// # Errors
    /// [`ClientError`].
    pub fn controller_version(&mut self) -> Result<ControllerVersion, ClientError> {
        self.request(&ClientPackage::GetControllerVersion, |p| match *p {
            ServerPackage::ControllerVersion {
                major,
                minor,
                bugfix,
                build,
            } => Some(ControllerVersion {
                major,
                minor,
                bugfix,
                build,
            }),
            _ => None,
        })
    }

    /// Sets up the output recipe `names` at `frequency` Hz; returns the types, in order.
    ///
    /// # Errors
    /// [`ClientError::Recipe`] naming the variable the controller does not have.
    pub fn setup_outputs(
        &mut self,
        frequency: f64,
        names: &str,
    ) -> Result<&[DataType], ClientError> {
        let (id, types) =
            self.request(
                &ClientPackage::SetupOutputs { frequency, names },
                |p| match p {
                    ServerPackage::OutputSetup { recipe_id, types } => {
                        Some((*recipe_id, (*types).to_owned()))
                    }
                    _ => None,
                },
            )?;
        let addr = self.addr.clone();
        DataType::parse_list(&types, names, &mut self.types).map_err(|source| {
            ClientError::Recipe {
                addr: addr.clone(),
                source,
            }
        })?;
        if id == 0 || self.types.len() != split_names(names).count() {
            return Err(ClientError::Recipe {
                addr,
                source: RecipeError::Refused,
            });
        }
        self.recipe_id = id;
        self.fields_len = offsets(&self.types, &mut self.offsets);
        Ok(&self.types)
    }

    /// Starts the stream.
    ///
    /// # Errors
    /// [`ClientError::Refused`] when the controller does not start it.
    pub fn start(&mut self) -> Result<(), ClientError> {
        let ok = self.request(&ClientPackage::Start, |p| match p {
            ServerPackage::Started { accepted } => Some(*accepted),
            _ => None,
        })?;
        if ok {
            Ok(())
        } else {
            Err(ClientError::Refused {
                addr: self.addr.clone(),
                what: "to start the RTDE stream",
            })
        }
    }

    /// The next data package of the output recipe (other packages are skipped).
    ///
    /// # Errors
    /// [`ClientError`]; [`ClientError::Fields`] when its length does not match the recipe.
    pub fn next_data(&mut self) -> Result<Data<'_>, ClientError> {
        loop {
            let (id, n) = match self.next_package()? {
                ServerPackage::Data { recipe_id, fields } => (recipe_id, fields.len()),
                _ => continue,
            };
            if id != self.recipe_id || n != self.fields_len {
                return Err(ClientError::Fields {
                    addr: self.addr.clone(),
                    recipe_id: id,
                    got: n,
                    expected: self.fields_len,
                });
            }
            let start = rtde::HEADER_LEN + 1;
            return Ok(Data {
                fields: &self.rx[start..start + n],
                offsets: &self.offsets,
            });
        }
    }
}
