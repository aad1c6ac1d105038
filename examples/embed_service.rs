//! Runs the REST service inside your own tokio program: binds 127.0.0.1:0, serves
//! [`cfm::service::router`], uploads a mesh with one plain HTTP request and stops.
//!
//! ```text
//! cargo run --release --example embed_service
//! ```

use cfm::mesh::synthetic;
use cfm::service::{self, AppState, ServiceConfig};
use std::io::{Read, Write};

#[tokio::main]
async fn main() -> std::io::Result<()> {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    let state = AppState::new(ServiceConfig::default());
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(service::serve(listener, state, async {
        let _ = stopped.await;
    }));
    println!("cfm service on http://{addr}");

    // POST /meshes with an OFF body: any HTTP client does; here a bare HTTP/1.1 request from
    // a blocking thread.
    let answer = tokio::task::spawn_blocking(move || -> std::io::Result<String> {
        let off = synthetic::off_text(&synthetic::icosphere(3));
        let mut conn = std::net::TcpStream::connect(addr)?;
        write!(
            conn,
            "POST /meshes HTTP/1.1\r\nhost: {addr}\r\ncontent-type: model/off\r\n\
             content-length: {}\r\nconnection: close\r\n\r\n{off}",
            off.len()
        )?;
        let mut answer = String::new();
        conn.read_to_string(&mut answer)?;
        Ok(answer)
    })
    .await
    .expect("client thread")?;
    println!("{}", answer.lines().next().unwrap_or_default()); // HTTP/1.1 201 Created
    println!("{}", answer.rsplit("\r\n\r\n").next().unwrap_or_default()); // {"id": ...}

    let _ = stop.send(());
    server.await.expect("server task")?;
    Ok(())
}
