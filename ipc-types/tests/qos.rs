use iceoryx2::prelude::*;

/// The torque topic: the plant reads only the newest command, but a recorder
/// (a test, a logger) may queue up to TORQUE_RECORD_BUFFER of them.
#[test]
fn torque_service_lets_a_recorder_queue_many_commands() {
    let ns = ipc_types::Namespace::new(&format!("qos-{}", std::process::id())).unwrap();
    let node = ipc_types::create_node("qos-test").unwrap();
    let svc = ipc_types::torque_service(&node, &ns).unwrap();
    assert_eq!(
        svc.static_config().subscriber_max_buffer_size(),
        ipc_types::TORQUE_RECORD_BUFFER
    );
    let _latest = ipc_types::subscriber(&svc, "torque", 1).unwrap();
    let _recorder = ipc_types::subscriber(&svc, "torque", ipc_types::TORQUE_RECORD_BUFFER).unwrap();
}
