"""Reaction to the estimated contacts: the joint admittance law of eq. 14 and its online
hook (the closed-loop experiment that drives a simulator is in
:mod:`contact_residuals.experiments.admittance`)."""

from contact_residuals.control.admittance import AdmittanceHook, JointAdmittance, admittance_hook

__all__ = ["AdmittanceHook", "JointAdmittance", "admittance_hook"]
