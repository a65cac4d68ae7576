"""Model interface (b): a generic LTI plant with a spec file (:mod:`offline.lti.spec`)
through the ROMPC synthesis (:mod:`offline.lti.stage`)."""
