"""The fleet's roles as Zenoh access control (pure): what each role may send, and why a
set of roles cannot run."""

from __future__ import annotations

from onboard.core.fleet import access_control, dictionary_users, roles_problem, summary


def test_each_vehicle_publishes_only_under_its_own_key_and_stations_only_watch() -> None:
    acl = access_control(["uav-1", "uav-2"], ["gcs-a"])
    assert acl["default_permission"] == "deny"
    by_id = {rule["id"]: rule for rule in acl["rules"]}
    assert by_id["uav-1 publishes"]["key_exprs"] == ["onboard/uav-1/**"]
    assert "put" in by_id["uav-1 publishes"]["messages"]
    assert by_id["uav-2 hears its target"]["key_exprs"] == ["onboard/uav-2/target"]
    assert "put" not in by_id["ground stations watch"]["messages"]
    assert by_id["ground stations select targets"]["key_exprs"] == ["onboard/*/target"]
    ingress = [r for r in acl["rules"] if r["flows"] == ["ingress"]]
    assert all(r["permission"] == "allow" for r in acl["rules"])
    assert all(k.startswith("onboard/") for r in ingress for k in r["key_exprs"])
    # Every policy names subjects that exist, and every named subject gets what leaves.
    subjects = {s["id"] for s in acl["subjects"]}
    assert {n for p in acl["policies"] for n in p["subjects"]} == subjects
    out = [p for p in acl["policies"] if p["rules"] == ["out to the fleet"]]
    assert out[0]["subjects"] == ["vehicle uav-1", "vehicle uav-2", "ground stations"]
    assert "uav-1, uav-2" in summary(acl)
    assert "off" in summary({"enabled": False})


def test_roles_that_cannot_run_say_why() -> None:
    users = dictionary_users("uav-1:a\n\ngcs-a:b:c\n")
    assert users == ["uav-1", "gcs-a"]
    assert dictionary_users("uav-1\n") is None
    assert roles_problem(True, ["uav-1"], ["gcs-a"], users) is None
    assert roles_problem(False, [], [], None) is None
    assert "name someone" in str(roles_problem(True, [], [], users))
    assert "usrpwd_dictionary" in str(roles_problem(True, ["uav-1"], [], None))
    assert "'uav-2' has no user:password line" in str(roles_problem(True, ["uav-2"], [], users))
