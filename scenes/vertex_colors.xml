<?xml version="1.0" encoding="utf-8"?>
<!-- Correspondence figures: the mesh is coloured by a per-vertex attribute "vertex_color" that
     mideform attaches (colour from each vertex's source position), a soft key light and a white
     background. Same ids and parameters as default.xml ($mesh, $res, $spp, $sppp). -->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="16"/>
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
        <rgb name="irradiance" value="1.2"/>
    </emitter>
    <emitter type="constant">
        <rgb name="radiance" value="0.55"/>
        <float name="sampling_weight" value="0"/>
    </emitter>
    <shape type="ply" id="mesh">
        <string name="filename" value="$mesh"/>
        <bsdf type="twosided"><bsdf type="diffuse">
            <texture type="mesh_attribute" name="reflectance">
                <string name="name" value="vertex_color"/>
            </texture>
        </bsdf></bsdf>
    </shape>
</scene>
