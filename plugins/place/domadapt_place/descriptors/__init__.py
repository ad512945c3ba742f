"""Global image descriptors for retrieval: each a plugin in the ``domadapt.descriptors`` entry-point group, which this
distribution declares (``GROUP``, an entry point of ``domadapt.groups``)."""

from domadapt.plugin import PluginGroup

from .base import Descriptor, DescriptorEnv, ImageStream

__all__ = ["Descriptor", "DescriptorEnv", "ImageStream", "GROUP"]

GROUP = PluginGroup("Descriptor plugins", "named in a task's options (`place_recognition`'s `descriptor`)")
