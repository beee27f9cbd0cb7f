#include "robust.inc"
