"""Tests of services.callbacks without a server: which URIs may be called, signatures, deliveries."""

from __future__ import annotations

import time

import pytest

from covpath.errors import InvalidInput
from services.callbacks import Subscriber, check_subscriber, check_uri, deliveries, signature, verify


@pytest.mark.parametrize("uri", ["http://127.0.0.1:8080/cb", "http://localhost/cb", "http://10.1.2.3/cb",
                                 "http://192.168.0.10/cb", "http://169.254.169.254/latest/meta-data",
                                 "http://[::1]/cb", "http://[fd00::1]/cb", "http://0.0.0.0/cb"])
def test_private_and_loopback_addresses_are_refused(uri: str) -> None:
    with pytest.raises(InvalidInput) as e:
        check_uri(uri, allow_private=False, field="subscriber.successUri")
    assert e.value.field == "subscriber.successUri" and "not a public address" in str(e.value)
    assert check_uri(uri, allow_private=True) == uri  # unless the setting allows them


@pytest.mark.parametrize("uri", ["ftp://example.com/x", "file:///etc/passwd", "http:///nohost",
                                 "http://user:pw@8.8.8.8/x", "https://no-such-host.invalid/x"])
def test_bad_uris_are_refused(uri: str) -> None:
    with pytest.raises(InvalidInput):
        check_uri(uri, allow_private="invalid" not in uri)


def test_public_addresses_pass() -> None:
    assert check_uri("https://8.8.8.8/hooks/covpath", allow_private=False)
    with pytest.raises(InvalidInput) as e:
        check_subscriber(Subscriber(failedUri="http://127.0.0.1/x"), allow_private=False)
    assert e.value.field == "subscriber.failedUri"


def test_signatures() -> None:
    body = b'{"jobID":"x"}'
    h = signature(body, "s3cret")
    assert h.startswith("t=") and ",v1=" in h and verify(body, h, "s3cret")
    assert not verify(body, h, "other") and not verify(b"{}", h, "s3cret")
    old = signature(body, "s3cret", t=int(time.time()) - 3600)
    assert not verify(body, old, "s3cret")  # too old: a replay
    assert not verify(body, "garbage", "s3cret")


def test_deliveries_pick_the_uri_of_the_event() -> None:
    subs = [{"successUri": "https://a.example/ok", "failedUri": "https://a.example/ko"},
            {"inProgressUri": "https://b.example/run"}]
    doc = {"jobID": "j1", "status": "successful"}
    (only,) = deliveries(subs, "successful", doc)
    assert only[0] == "https://a.example/ok" and only[2]["X-Covpath-Event"] == "successful"
    assert [d[0] for d in deliveries(subs, "running", doc)] == ["https://b.example/run"]
    assert deliveries(subs, "dismissed", doc) == []


@pytest.mark.parametrize("uri", ["http://example.com:99999/cb", "http://example.com:abc/cb",
                                 "http://ex\nample.com/cb", "http://example.com/a b"])
def test_malformed_uris_are_refused_when_parsed(uri: str) -> None:
    import pydantic

    with pytest.raises(pydantic.ValidationError):
        Subscriber(successUri=uri)
    with pytest.raises(InvalidInput):
        check_uri(uri, allow_private=True)
