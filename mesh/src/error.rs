//! Why a mesh could not be opened.

/// Why [`crate::Mesh::open`] failed.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The [`crate::MeshConfig`] is not usable (a bad name, a duplicate, no endpoint).
    #[error("mesh configuration: {0}")]
    Config(String),
    /// Zenoh refused the configuration or could not open the session or declare an entity.
    #[error("zenoh: {0}")]
    Zenoh(zenoh::Error),
    /// A certificate set could not be made or written (`certs`).
    #[error("certificates: {0}")]
    Certs(String),
    /// The publisher thread could not be started.
    #[error("mesh publisher thread: {0}")]
    Thread(std::io::Error),
}
