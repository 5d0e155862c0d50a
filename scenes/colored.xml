<?xml version="1.0" encoding="utf-8"?>
<!-- A coloured environment: a sky-blue surround and a warm key light that follows the camera; the
     mesh is a clay-coloured diffuse. The surround is fixed (no id "background", so no random
     backgrounds): for previews and figures. -->
<scene version="3.0.0">
    <default name="res" value="224"/>
    <default name="spp" value="8"/>
    <default name="sppp" value="1"/>
    <integrator type="direct_projective">
        <integer name="sppc" value="$spp"/>
        <integer name="sppp" value="$sppp"/>
        <integer name="sppi" value="0"/>
    </integrator>
    <sensor type="perspective" id="sensor">
        <float name="fov" value="45"/>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="box"/>
            <boolean name="sample_border" value="true"/>
        </film>
    </sensor>
    <emitter type="directional" id="light">
        <vector name="direction" value="0, 0, -1"/>
        <rgb name="irradiance" value="2.2, 1.9, 1.5"/>
    </emitter>
    <emitter type="constant">
        <rgb name="radiance" value="0.35, 0.55, 0.85"/>
        <float name="sampling_weight" value="0"/>
    </emitter>
    <shape type="ply" id="mesh">
        <string name="filename" value="$mesh"/>
        <bsdf type="twosided"><bsdf type="diffuse"><rgb name="reflectance" value="0.65, 0.45, 0.35"/></bsdf></bsdf>
    </shape>
</scene>
