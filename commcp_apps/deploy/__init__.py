"""``commcp deploy``: the secure profile (certificates, the router's access control) and
multi-host deployment from a site manifest (docs/security.md, deploy/README.md)."""
