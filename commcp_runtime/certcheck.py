"""The certificates a Zenoh configuration names, checked before the session opens.

Zenoh (rustls) refuses an expired certificate, or one another CA signed, at the TLS
handshake, and the process that presents it hears only that it cannot connect (a client)
or nothing at all (a router: the peer's side fails). So every ``commcp`` process checks the
certificate it will present (``connect_certificate``, ``listen_certificate``) and the CA
(``root_ca_certificate``) first, and stops with one line naming the file and why:
``<cert>: certificate expired on 2021-01-01 00:00:00 UTC ...`` or ``<cert>: certificate not
signed by the run's CA <ca> (...)``. The dates are read from the certificate itself (DER);
the signature and key are checked by OpenSSL (Python's ``ssl``) in a TLS handshake held in
memory, the certificate's side against a peer that trusts the CA alone. A file that does
not exist is left to Zenoh, which names it.
"""

from __future__ import annotations

import datetime as dt
import os
import ssl

from commcp_runtime.errors import CommCPError

RENEW = "make new ones with `commcp deploy certs`"


def _tlv(data: bytes, at: int) -> tuple[int, int, int]:
    """(tag, start of the content, end of the content) of the DER element at ``at``."""
    if at + 2 > len(data):
        raise ValueError("truncated DER")
    tag, length, start = data[at], data[at + 1], at + 2
    if length & 0x80:
        n = length & 0x7F
        length, start = int.from_bytes(data[start : start + n], "big"), start + n
    if start + length > len(data):
        raise ValueError("truncated DER")
    return tag, start, start + length


def _time(tag: int, text: str) -> dt.datetime:
    fmt = "%y%m%d%H%M%SZ" if tag == 0x17 else "%Y%m%d%H%M%SZ"  # UTCTime, GeneralizedTime
    return dt.datetime.strptime(text, fmt).replace(tzinfo=dt.UTC)


def validity(der: bytes) -> tuple[dt.datetime, dt.datetime]:
    """(notBefore, notAfter) of a DER certificate."""
    _, cert, _ = _tlv(der, 0)  # Certificate
    _, at, _ = _tlv(der, cert)  # TBSCertificate
    tag, _, end = _tlv(der, at)
    if tag == 0xA0:  # [0] version
        at = end
    for _ in range(3):  # serialNumber, signature, issuer
        at = _tlv(der, at)[2]
    _, at, _ = _tlv(der, at)  # validity
    times = []
    for _ in range(2):
        tag, start, end = _tlv(der, at)
        times.append(_time(tag, der[start:end].decode("ascii")))
        at = end
    return times[0], times[1]


def _dates(path: str) -> tuple[dt.datetime, dt.datetime]:
    try:
        with open(path, encoding="ascii") as f:
            der = ssl.PEM_cert_to_DER_cert(f.read())
        return validity(der)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise CommCPError(f"{path}: not a PEM certificate ({exc})") from None


def check_dates(path: str, what: str, now: dt.datetime | None = None) -> None:
    """CommCPError unless the certificate at ``path`` is valid now."""
    not_before, not_after = _dates(path)
    now = now or dt.datetime.now(dt.UTC)
    if now > not_after:
        raise CommCPError(f"{path}: {what} expired on {not_after:%Y-%m-%d %H:%M:%S} UTC; {RENEW}")
    if now < not_before:
        raise CommCPError(f"{path}: {what} not valid before {not_before:%Y-%m-%d %H:%M:%S} UTC (check the clock)")


def _handshake(client: ssl.SSLObject, server: ssl.SSLObject, pipes: tuple[ssl.MemoryBIO, ...]) -> None:
    c_in, c_out, s_in, s_out = pipes
    done = [False, False]
    for _ in range(20):
        for i, (side, out, into) in enumerate(((client, c_out, s_in), (server, s_out, c_in))):
            if not done[i]:
                try:
                    side.do_handshake()
                    done[i] = True
                except ssl.SSLWantReadError:
                    pass
            into.write(out.read())
        if all(done):
            return
    raise ssl.SSLError("the in-memory TLS handshake did not finish")


def check_signed(cert: str, key: str, ca: str) -> None:
    """CommCPError unless ``cert`` (with its ``key``) is signed by the CA in ``ca``."""
    presenter = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    try:
        presenter.load_cert_chain(cert, key)
    except (OSError, ssl.SSLError) as exc:
        raise CommCPError(f"{cert}: certificate and key {key} cannot be used together ({exc})") from None
    verifier = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    verifier.check_hostname = False
    try:
        verifier.load_verify_locations(ca)
    except (OSError, ssl.SSLError) as exc:
        raise CommCPError(f"{ca}: not a CA certificate ({exc})") from None
    pipes = tuple(ssl.MemoryBIO() for _ in range(4))
    client = verifier.wrap_bio(pipes[0], pipes[1])
    server = presenter.wrap_bio(pipes[2], pipes[3], server_side=True)
    try:
        _handshake(client, server, pipes)
    except ssl.SSLCertVerificationError as exc:
        raise CommCPError(f"{cert}: certificate not signed by the run's CA {ca} ({exc.verify_message})") from None
    except ssl.SSLError as exc:
        raise CommCPError(f"{cert}: cannot check it against the CA {ca} ({exc.reason or exc})") from None


def check_tls(tls: dict[str, object]) -> None:
    """Check the CA and each certificate a Zenoh ``transport/link/tls`` section names (paths
    already resolved); CommCPError, one line, on the first that cannot serve."""
    ca = tls.get("root_ca_certificate")
    ca = ca if isinstance(ca, str) and os.path.isfile(ca) else None
    if ca:
        check_dates(ca, "CA certificate")
    for side in ("connect", "listen"):
        cert, key = tls.get(f"{side}_certificate"), tls.get(f"{side}_private_key")
        if not isinstance(cert, str) or not os.path.isfile(cert):
            continue
        check_dates(cert, "certificate")
        if ca and isinstance(key, str) and os.path.isfile(key):
            check_signed(cert, key, ca)
