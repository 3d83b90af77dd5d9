//! When the process runs out of file descriptors, the pose server's accept loop backs off
//! instead of spinning: a connection waiting in the listen queue makes every `accept` fail at
//! once with EMFILE, so a loop that retries at once calls it hundreds of thousands of times a
//! second on a full core. Its own test binary: it lowers the descriptor limit of the process.

use std::io::{BufRead as _, BufReader, Write as _};
use std::net::TcpStream;
use std::time::Duration;

use aplomb_control::ControlParams;
use aplomb_description::load_robot;
use aplomb_teleop::server::{PoseServer, ServerOptions};

fn nofile() -> libc::rlimit {
    let mut limit = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes the struct it is given
    assert_eq!(unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) }, 0);
    limit
}

fn set_nofile(limit: &libc::rlimit) {
    // SAFETY: setrlimit reads the struct it is given
    assert_eq!(unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, limit) }, 0);
}

#[test]
fn the_accept_loop_backs_off_when_descriptors_run_out() {
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let model = robot.compile().unwrap();
    let (spec, _) = aplomb_runtime::assemble(&robot, &model, ControlParams::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("aplomb-teleop-emfile-{}", std::process::id()));
    let options = ServerOptions {
        bind: "127.0.0.1:0".parse().unwrap(),
        pose_file: dir.join("poses.yaml"),
        ..ServerOptions::default()
    };
    let (server, _hook) = PoseServer::start(&model, &spec, options).unwrap();
    let addr = server.local_addr();

    let saved = nofile();
    let open = std::fs::read_dir("/proc/self/fd").unwrap().count() as u64;
    set_nofile(&libc::rlimit { rlim_cur: open + 16, rlim_max: saved.rlim_max });
    let mut hog = Vec::new();
    while let Ok(f) = std::fs::File::open("/dev/null") {
        hog.push(f);
    }
    drop(hog.pop()); // one left: the client's socket
    let client = TcpStream::connect(addr);
    let before = server.accept_errors();
    std::thread::sleep(Duration::from_millis(500));
    let errors = server.accept_errors() - before;
    drop(hog);
    set_nofile(&saved);
    let mut client = client.expect("the client's socket");
    println!("{errors} failed accepts in 0.5 s with the descriptors exhausted");
    assert!(errors >= 1, "accept never failed: the test did not exhaust the descriptors");
    assert!(errors < 100, "{errors} failed accepts in 0.5 s: the accept loop spins");
    // once descriptors are back, the waiting connection is served
    client.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    client.write_all(b"{\"op\":\"model\"}\n").unwrap();
    let mut line = String::new();
    BufReader::new(&client).read_line(&mut line).unwrap();
    assert!(line.contains("\"robot\":\"op3\""), "{line}");
}
