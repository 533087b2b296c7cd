//! Who may reach which key: zenoh's own access control, built from the auth
//! file, so that a peer's identity in the log comes from the transport.
//!
//! zenoh 1.10 does not tell a queryable which session a query came from (a
//! query's `source_info` and our request's `zid` are both written by the
//! sender). Its access control does know: it matches each session's
//! authenticated user name (usrpwd) and certificate common name (mTLS). So
//! every operator gets a key of its own, `arm/NS/control/op/NAME`, and the
//! access-control rules admit a query on it only from a session
//! authenticated as NAME. A request that reaches the gateway on that key was
//! sent by NAME; any other request reaches it only on `arm/NS/control`,
//! where nothing but reading is served.
//!
//! The rules also close everything else: a remote session may subscribe to
//! telemetry, stats and events and query `control` and `stats`, nothing more
//! (no publishing on our keys, no queries elsewhere, no admin space).

use serde_json::json;

/// `arm/<ns>/control/op/<name>`: the key of one operator's change requests.
pub fn op_key(namespace: &str, name: &str) -> String {
    format!("arm/{namespace}/{OP_TOPIC}/{name}")
}

/// The topic under `arm/<ns>/` of the operators' keys.
pub const OP_TOPIC: &str = "control/op";

/// Who may change the system: user names (usrpwd) and certificate common
/// names (mTLS), each allowed only its own key.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Operators {
    pub users: Vec<String>,
    pub cert_names: Vec<String>,
}

impl Operators {
    pub fn contains(&self, name: &str) -> bool {
        self.users.iter().chain(&self.cert_names).any(|n| n == name)
    }
    pub fn is_empty(&self) -> bool {
        self.users.is_empty() && self.cert_names.is_empty()
    }
}

/// The `access_control` section of the gateway's zenoh configuration.
pub fn config(namespace: &str, ops: &Operators) -> serde_json::Value {
    let k = |t: &str| format!("arm/{namespace}/{t}");
    let mut rules = vec![
        json!({
            "id": "read-subscribe",
            "messages": ["declare_subscriber"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [k("telemetry"), k("stats"), k("events")],
        }),
        json!({
            "id": "read-query",
            "messages": ["query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [k("control"), k("stats")],
        }),
        json!({
            "id": "gateway-out",
            "messages": ["put", "reply", "declare_queryable"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [format!("arm/{namespace}/**")],
        }),
    ];
    let mut subjects = vec![json!({ "id": "anyone" })];
    let mut policies = vec![json!({
        "rules": ["read-subscribe", "read-query", "gateway-out"],
        "subjects": ["anyone"],
    })];
    let mut add = |kind: &str, field: &str, name: &str| {
        let id = format!("{kind}-{name}");
        rules.push(json!({
            "id": id,
            "messages": ["query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [op_key(namespace, name)],
        }));
        subjects.push(json!({ "id": id, field: [name] }));
        policies.push(json!({ "rules": [id], "subjects": [id] }));
    };
    for u in &ops.users {
        add("user", "usernames", u);
    }
    for c in &ops.cert_names {
        add("cert", "cert_common_names", c);
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_operator_gets_only_its_own_key_and_zenoh_accepts_the_rules() {
        let ops = Operators {
            users: vec!["alice".into()],
            cert_names: vec!["operator-bob".into()],
        };
        let acl = config("lab", &ops);
        let rules = acl["rules"].as_array().unwrap();
        let alice = rules.iter().find(|r| r["id"] == "user-alice").unwrap();
        assert_eq!(alice["key_exprs"], json!(["arm/lab/control/op/alice"]));
        let subjects = acl["subjects"].as_array().unwrap();
        assert!(subjects
            .iter()
            .any(|s| s["id"] == "cert-operator-bob"
                && s["cert_common_names"] == json!(["operator-bob"])));
        // zenoh parses it and opens a session with it
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &acl.to_string()).unwrap();
        crate::set(&mut c, "listen/endpoints", "[]").unwrap();
        crate::set(&mut c, "scouting/multicast/enabled", "false").unwrap();
        use zenoh::Wait as _;
        let s = zenoh::open(c)
            .wait()
            .expect("zenoh refused the access control rules");
        let _ = s.close().wait();
    }
}
