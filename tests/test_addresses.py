"""Address checks of the configuration: host names, IPv4 addresses, ports."""

from __future__ import annotations

import re

import pytest

from coop_fc.addresses import check_host, check_port, split_host_port


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "router.lab-1.local", "a" * 63,
                                  "drone7.", "10.0.0.2"])
def test_hosts_that_can_be_resolved_pass(host):
    check_host("host", host)


@pytest.mark.parametrize("host", ["", "not a host", "999.1.1.1", "1.2.3", "-a.b", "a-.b",
                                  "a..b", "a" * 64, "::1", "[::1]", "héte"])
def test_hosts_that_are_neither_ipv4_nor_a_host_name_are_refused(host):
    reason = f"host: must be an IPv4 address or a host name, got {host!r}"
    with pytest.raises(ValueError, match=re.escape(reason)):
        check_host("host", host)


def test_port_zero_only_where_it_means_any():
    check_port("p", 0, any_ok=True)
    with pytest.raises(ValueError, match=r"p: must be in 1..65535, got 0"):
        check_port("p", 0)
    with pytest.raises(ValueError, match=r"p: must be 0 \(any\) or in 1..65535, got 65536"):
        check_port("p", 65536, any_ok=True)
    assert split_host_port("x", "[::1]:7447") == ("[::1]", 7447)
    with pytest.raises(ValueError, match=re.escape("x: must be HOST:PORT, got '1.2.3.4:²'")):
        split_host_port("x", "1.2.3.4:²")


def test_an_address_cut_from_a_longer_value_is_refused_quoting_the_whole_value():
    # a URL's HOST:PORT once quoted alone: "must be HOST:PORT, got '1.2.3.4'" for 'udp/1.2.3.4'
    with pytest.raises(ValueError, match=re.escape(
            "x: must be udp/HOST:PORT, got 'udp/1.2.3.4'")):
        split_host_port("x", "1.2.3.4", form="udp/HOST:PORT", given="udp/1.2.3.4")
