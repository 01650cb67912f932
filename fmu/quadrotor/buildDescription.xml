<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <!-- Build description (FMI 2.0.4 / 3.0 format) for the Quadrotor source-code FMU. -->
  <BuildConfiguration modelIdentifier="Quadrotor">
    <SourceFileSet language="C99">
      <SourceFile name="model.c"/>
      <SourceFile name="fmi2Functions.c"/>
    </SourceFileSet>
    <Library name="m"/>
  </BuildConfiguration>
</fmiBuildDescription>
